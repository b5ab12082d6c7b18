//! Thread control for small work: candle's CPU ops and gemm split every op across the rayon pool, which costs more
//! than it saves on the tiny tensors of autoregressive decoding (`[1, t, 52]`).

use std::sync::OnceLock;

/// Runs `f` on a one-thread rayon pool, so every candle op and gemm call inside it runs on one thread without
/// cross-thread synchronisation. Falls back to the caller's pool if a pool cannot be built.
pub fn single_threaded<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    static POOL: OnceLock<Option<rayon::ThreadPool>> = OnceLock::new();
    match POOL.get_or_init(|| rayon::ThreadPoolBuilder::new().num_threads(1).build().ok()) {
        Some(pool) => pool.install(f),
        None => f(),
    }
}

/// The threads of candle's elementwise pool, as candle 0.11 counts them when it builds the pool: `CANDLE_NUM_THREADS`
/// when set to a positive number, else candle's rayon thread count.
///
/// The pool runs every elementwise op of 64K values or more (a backward's gradient adds among them), and after
/// each op its workers spin 25,000 PAUSE instructions before they park: a fixed count, so 0.66 ms on an AMD EPYC
/// family 25 model 1 and about 1.75 ms on a 2.0 GHz Skylake-SP, on a vCPU that the rayon pool of this crate's
/// kernels needs. `.cargo/config.toml` sets `CANDLE_NUM_THREADS=1` for everything cargo runs, so those ops run on
/// the calling thread and nothing spins; a program of its own should set it before its first candle op.
pub fn candle_elementwise_threads() -> usize {
    std::env::var("CANDLE_NUM_THREADS")
        .ok()
        .and_then(|s| s.trim().parse::<usize>().ok())
        .filter(|&n| n > 0)
        .unwrap_or_else(candle_core::utils::get_num_threads)
}

#[cfg(test)]
mod tests {
    use super::candle_elementwise_threads;

    /// `.cargo/config.toml` gives every command cargo runs one elementwise thread (a value set in the environment
    /// wins, so this fails when someone runs the tests with another).
    #[test]
    fn cargo_runs_candle_elementwise_ops_on_the_calling_thread() {
        assert_eq!(
            candle_elementwise_threads(),
            1,
            "CANDLE_NUM_THREADS is {:?}: .cargo/config.toml sets it to 1",
            std::env::var("CANDLE_NUM_THREADS")
        );
    }
}
