//! Colours, the palette and the toolkit's fading colour band.

use serde::{Deserialize, Serialize};

/// An RGB colour.
pub type Rgb = [u8; 3];

/// The colours of every layer. Defaults are the toolkit's (`SemanticVisualizer.color`) plus the base map's grey and
/// ParkPredict's candidate purple.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Palette {
    /// Everything that is not drawn (outside the lot, non-drivable ground, crop padding): (0, 0, 0).
    pub background: Rgb,
    /// The drivable area: (193, 193, 193), the grey of `base_map.png`. Ignored when a base map image is used (its own
    /// colours are kept, as the toolkit does).
    pub drivable: Rgb,
    /// Free parking spots: (0, 255, 0).
    pub spot: Rgb,
    /// Static obstacles: (0, 0, 255).
    pub obstacle: Rgb,
    /// Other agents (current box; the tail fades from half this colour): (255, 255, 0).
    pub agent: Rgb,
    /// The target vehicle of a crop: (255, 0, 0).
    pub ego: Rgb,
    /// A candidate spot painted by [`crate::Renderer::paint_spot`]: (128, 0, 128).
    pub candidate: Rgb,
}

impl Default for Palette {
    fn default() -> Self {
        Palette {
            background: [0, 0, 0],
            drivable: [193, 193, 193],
            spot: [0, 255, 0],
            obstacle: [0, 0, 255],
            agent: [255, 255, 0],
            ego: [255, 0, 0],
            candidate: [128, 0, 128],
        }
    }
}

/// The toolkit's `_color_transition(max, steps)`: `steps + 1` colours, oldest first. `steps = 0` gives `[max]`;
/// otherwise `[max/2, ..., max]` where the intermediate colours ramp only half way (`int(min + i·(max−min)/2/steps)`)
/// and the last one jumps to `max`.
pub fn color_band(max: Rgb, steps: usize) -> Vec<Rgb> {
    if steps == 0 {
        return vec![max];
    }
    let min = max.map(|c| c / 2);
    let mut band = Vec::with_capacity(steps + 1);
    band.push(min);
    for i in 1..steps {
        let mut c = [0u8; 3];
        for k in 0..3 {
            let lo = f64::from(min[k]);
            let d = (i as f64) * (f64::from(max[k]) - lo);
            c[k] = (lo + d / 2.0 / steps as f64) as u8;
        }
        band.push(c);
    }
    band.push(max);
    band
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn band_matches_the_documented_values() {
        let r: Vec<u8> = color_band([255, 255, 0], 5).iter().map(|c| c[0]).collect();
        assert_eq!(r, vec![127, 139, 152, 165, 178, 255]);
        let r: Vec<u8> = color_band([255, 0, 0], 10).iter().map(|c| c[0]).collect();
        assert_eq!(r, vec![127, 133, 139, 146, 152, 159, 165, 171, 178, 184, 255]);
        assert_eq!(color_band([255, 255, 0], 0), vec![[255, 255, 0]]);
        assert_eq!(color_band([255, 255, 0], 1), vec![[127, 127, 0], [255, 255, 0]]);
    }
}
