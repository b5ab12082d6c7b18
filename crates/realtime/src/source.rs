//! The intent model as the trajectory crate's [`IntentSource`], so [`trajectory::MultimodalPredictor::predict_top_k`]
//! can take its intents from [`intent::IntentPredictor`] (neither model crate knows the other).

use dlp_data::token::InstanceToken;
use dlp_data::Scene;
use intent::{IntentKind, IntentPrediction, IntentPredictor};
use trajectory::{IntentHypothesis, IntentSource};

/// The top-k intents of an [`IntentPrediction`] as trajectory hypotheses (spot ids kept for painting; lane and
/// bypass intents carry their point only).
pub fn hypotheses(prediction: &IntentPrediction, k: usize) -> Vec<IntentHypothesis> {
    prediction
        .intents
        .iter()
        .take(k)
        .map(|i| IntentHypothesis {
            position_m: i.position_m,
            spot_id: match i.kind {
                IntentKind::Spot { id } => Some(id),
                IntentKind::Lane { .. } | IntentKind::Bypass => None,
            },
            probability: i.probability,
        })
        .collect()
}

/// [`IntentPredictor`] as an [`IntentSource`].
pub struct ModelIntents<'p, 'l>(pub &'p IntentPredictor<'l>);

impl IntentSource for ModelIntents<'_, '_> {
    fn top_k(&self, scene: &Scene, inst: InstanceToken, k: usize) -> trajectory::Result<Vec<IntentHypothesis>> {
        let p = self.0.predict(scene, inst).map_err(|e| trajectory::Error::Input {
            reason: format!("intent model on instance {inst}: {e}"),
        })?;
        Ok(hypotheses(&p, k))
    }
}
