//! The gradient checks (`grad_check.rs`) and the fused block's checks (`conv_tail.rs`) with every kernel on 16
//! f32 lanes, AVX-512's width, through pulp's portable 512-bit emulation ([`layers::simd::Choice::Emulated16`]):
//! the row tails, overlapping tile ends, widened blocks and scalar fallbacks that an AVX-512 CPU takes are
//! checked on any CPU.

fn setup() {
    layers::simd::set_choice(layers::simd::Choice::Emulated16);
}

#[path = "grad_check.rs"]
mod grad_check;

#[path = "conv_tail.rs"]
mod conv_tail;

#[test]
fn the_kernels_run_on_sixteen_emulated_lanes() {
    setup();
    assert_eq!(layers::simd::name(), "emulated16");
}
