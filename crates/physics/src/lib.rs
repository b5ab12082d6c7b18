//! The physics baseline of ParkPredict+: an extended Kalman filter with a constant turn rate and velocity (CTRV)
//! model, filtered over a pose history and propagated over the horizon, and the intent scores derived from how
//! close the propagated path passes to each candidate.
//!
//! The paper's "EKF" numbers were constants typed into a notebook (the reference has no EKF code); this crate is a
//! real, documented filter. It is pure physics: the only fitted quantity is the softmax temperature of the intent
//! scores ([`fit_temperature`], a one-parameter maximum-likelihood fit). It knows nothing of candle, images or
//! models, and works in whatever frame its input is given in (world, or the body frame at t = 0 that the
//! trajectory model uses).
//!
//! - [`motion`]: the CTRV model and its Jacobian, without the ω → 0 singularity.
//! - [`Ekf`]: [`filter`](Ekf::filter) a history into an [`EkfState`], [`propagate`](Ekf::propagate) it,
//!   or both at once with [`predict`](Ekf::predict); noise levels and the stop floor / speed decay in
//!   [`EkfConfig`].
//! - [`intent`]: distance from each candidate to the path, `softmax(−d / T)`, and the temperature fit.
//!
//! ```
//! use physics::{Ekf, EkfConfig, IntentBaseline};
//!
//! // A car driving along +x at 2 m/s, sampled every 0.4 s.
//! let history: Vec<[f64; 3]> = (0..10).map(|i| [0.8 * f64::from(i) - 7.2, 0.0, 0.0]).collect();
//! let ekf = Ekf::new(EkfConfig::default())?;
//! let state = ekf.filter(&history, 0.4)?;
//! assert!((state.speed_mps - 2.0).abs() < 1e-6);
//! let future = ekf.propagate(&state, 10, 0.4)?;
//! assert!((future[9][0] - 8.0).abs() < 1e-6); // 4 s ahead
//!
//! // A spot on the path is likelier than one 5 m to the side.
//! let baseline = IntentBaseline { ekf, horizon_steps: 10, dt_s: 0.4, temperature_m: 2.0 };
//! let scores = baseline.score(&history, &[[4.0, 0.5], [4.0, 5.0]])?;
//! assert!(scores[0].probability > 0.9);
//! # Ok::<(), physics::PhysicsError>(())
//! ```

pub mod config;
pub mod ekf;
pub mod error;
pub mod fit;
pub mod intent;
mod linalg;
pub mod motion;

pub use config::EkfConfig;
pub use ekf::{Ekf, EkfState, PoseLike};
pub use error::{PhysicsError, Result};
pub use intent::{
    candidate_distances, distance_to_path, fit_temperature, log_likelihood, softmax_probabilities, CandidateScore,
    IntentBaseline,
};
