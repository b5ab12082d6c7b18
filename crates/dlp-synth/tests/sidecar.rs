//! The sidecar `<PREFIX>_synth.json`: for every vehicle that parked, its spot, the frame it committed to it and the
//! frame its manoeuvre began, consistent with its track; written beside the scene and read back; the DLP files are
//! unchanged by it.

use dlp_data::sidecar::{Phase, SynthSidecar};
use dlp_data::{Lot, Scene};
use dlp_synth::{generate_scene, SynthConfig};

#[test]
fn each_parking_is_committed_then_manoeuvred_and_ends_in_its_spot() {
    let cfg = SynthConfig {
        duration_s: 150.0,
        arrivals_per_min: 8.0,
        ..SynthConfig::with_seed(11)
    };
    let lot = Lot::dlp();
    let out = generate_scene(&cfg, &lot, 1).expect("scene");
    let parkings = &out.sidecar.parkings;
    assert_eq!(parkings.len(), out.stats.parked, "one entry per vehicle that parked");
    assert!(parkings.len() >= 5, "{:?}", out.stats);
    let scene = &out.scene;
    let phases = out.sidecar.phases();
    let mut committed_before_manoeuvre = 0;
    for p in parkings {
        assert!(p.committed_frame <= p.maneuver_frame, "{p:?}");
        committed_before_manoeuvre += usize::from(p.committed_frame < p.maneuver_frame);
        let agent = scene.agent(p.agent_token).expect("the agent is in the scene");
        let track = scene.agent_instances(agent.token).expect("track");
        let frame_of = |i: &dlp_data::types::Instance| scene.frame_index(i.frame).expect("frame");
        let (first, last) = (frame_of(track[0]), frame_of(track[track.len() - 1]));
        assert!(
            first <= p.committed_frame && p.maneuver_frame <= last,
            "{p:?} outside its track {first}..={last}"
        );
        // Standing in the spot at some point after the manoeuvre began.
        let spot = lot.spot(p.spot_id).expect("a spot of the lot");
        assert!(
            track
                .iter()
                .any(|i| frame_of(i) >= p.maneuver_frame && spot.contains(i.coords_m)),
            "{p:?} never stands in spot {}",
            p.spot_id
        );
        assert_eq!(
            phases.phase(p.agent_token, p.committed_frame.saturating_sub(1)),
            if p.committed_frame > 0 {
                Phase::Undecided
            } else {
                Phase::Committed
            }
        );
        assert_eq!(phases.phase(p.agent_token, p.maneuver_frame), Phase::Manoeuvring);
    }
    // Drivers who pick a spot within 17 m of it start parking in the same step, so the committed phase can be
    // empty; it is not empty for all of them.
    assert!(committed_before_manoeuvre > 0, "{parkings:?}");
    // An agent that never parked is undecided throughout.
    let never = scene
        .agents()
        .iter()
        .find(|a| parkings.iter().all(|p| p.agent_token != a.token))
        .expect("an agent that did not park");
    assert_eq!(phases.phase(never.token, 0), Phase::Undecided);

    // Written beside the scene, read back equal; the DLP reader ignores it.
    let dir = tempfile::tempdir().expect("tempdir");
    let prefix = dir.path().join(&out.stats.name);
    out.save(&prefix).expect("save");
    assert!(dir.path().join("SYN_0001_synth.json").is_file());
    assert_eq!(SynthSidecar::load(&prefix).expect("load"), Some(out.sidecar.clone()));
    let reloaded = Scene::load_json(&prefix).expect("the DLP files load");
    assert_eq!(reloaded.parts(), scene.parts());
    assert_eq!(SynthSidecar::load(&dir.path().join("NONE")).expect("absent"), None);
}

#[test]
fn a_bad_sidecar_is_an_error_naming_the_file_and_field() {
    let dir = tempfile::tempdir().expect("tempdir");
    let prefix = dir.path().join("SYN_0001");
    let path = SynthSidecar::path_of(&prefix);
    let agent = "ab".repeat(20);
    let cases = [
        (r#"{"format": 2, "parkings": []}"#.to_string(), "format"),
        (
            format!(
                r#"{{"format": 1, "parkings": [{{"agent_token": "{agent}", "spot_id": 3, "committed_frame": 9, "maneuver_frame": 4}}]}}"#
            ),
            "parkings[0].maneuver_frame",
        ),
        (
            r#"{"format": 1, "parkings": [{"agent_token": "xyz"}]}"#.to_string(),
            "parkings[0].agent_token",
        ),
        (r#"{"format": 1, "parkings": [{"#.to_string(), "parkings"),
    ];
    for (text, field) in cases {
        std::fs::write(&path, &text).expect("write");
        let msg = SynthSidecar::load(&prefix).expect_err(&text).to_string();
        assert!(
            msg.contains("SYN_0001_synth.json") && msg.contains(field),
            "{text}: {msg}"
        );
    }
}
