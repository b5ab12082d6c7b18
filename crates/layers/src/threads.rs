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
