//! The second-generation intent model (issue 15), beside Table I: one picture per (vehicle, frame) at the paper's
//! window and resolution, a fully convolutional encoder-decoder run once per group, each spot candidate scored
//! from the features read at its pixel ([`layers::readout`]) with its scalar features and a pooled summary, the
//! bypass from the summary and the vehicle's own scalars; trained with the listwise
//! [`group_softmax_loss`](crate::group_softmax_loss) over each group ([`group_logits`]). All candidates of a group
//! cost one encoder pass.

mod config;
mod inputs;
mod model;
mod train;

pub use config::DenseConfig;
pub use inputs::{
    dense_group, DenseBatch, DenseGroup, APPROACH_STRIDES, CTRV_HORIZONS_S, HISTORY_STRIDES, SPOT_FEATURES,
    VEHICLE_FEATURES,
};
pub use model::{group_logits, DenseLogits, DenseModel, SpotPixel};
pub use train::{evaluate_dense_dir, load_dense, rank_dense_by_label, train_dense, DenseTrainer};
