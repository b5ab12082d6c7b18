//! Per-thread scratch buffers of the convolution kernels: a tile's packed weights, a widened block, an item's
//! padded planes. They were allocated, grown and freed per item and tile: at the trajectory model's shapes (100
//! px, batch 320: 320 items of 0.16 MFLOP in conv3) the allocator's calls and its arena lock were a seventh of
//! conv3's forward in `perf`.
//!
//! A user takes the thread's buffer and gives it back when done ([`take`], [`give_back`]), so no borrow is held
//! across the kernel: a task that runs in between on the same thread (stolen while a caller waits) finds the
//! slot empty and starts from a fresh buffer. The contents mean nothing: every user sets the length it needs
//! and overwrites what it reads.

use std::cell::Cell;
use std::thread::LocalKey;

/// One thread-local slot.
pub(super) type Slot = LocalKey<Cell<Vec<f32>>>;

thread_local! {
    /// A register tile's packed weights ([`super::direct`]).
    pub(super) static PACKED: Cell<Vec<f32>> = const { Cell::new(Vec::new()) };
    /// A widened block of output rows ([`super::direct`]).
    pub(super) static WIDE: Cell<Vec<f32>> = const { Cell::new(Vec::new()) };
    /// An item's zero-padded planes (the input gradient's padded output gradient).
    pub(super) static PADDED: Cell<Vec<f32>> = const { Cell::new(Vec::new()) };
}

/// This thread's buffer of `slot` (empty when another user has it).
pub(super) fn take(slot: &'static Slot) -> Vec<f32> {
    slot.with(Cell::take)
}

/// Returns `buf` to this thread's `slot` for the next user.
pub(super) fn give_back(slot: &'static Slot, buf: Vec<f32>) {
    slot.with(|c| c.set(buf));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_buffer_in_use_leaves_a_second_user_a_fresh_one_and_comes_back() {
        let mut outer = take(&PACKED);
        outer.clear();
        outer.extend([1.0; 100]);
        let inner = take(&PACKED);
        assert_eq!(inner.capacity(), 0, "the nested user got the buffer in use");
        give_back(&PACKED, inner);
        give_back(&PACKED, outer);
        let again = take(&PACKED);
        assert!(again.capacity() >= 100, "the thread's buffer came back");
        give_back(&PACKED, again);
    }
}
