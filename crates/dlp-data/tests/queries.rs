//! Query behaviour beyond the golden cases: non-uniform frame times, grid resampling, validation of foreign records.

use dlp_data::synthetic::random_walk_scene;
use dlp_data::{Error, Scene, ScenePaths, FRAME_PERIOD_S, FRAME_TIME_TOL_S};

fn paths() -> ScenePaths {
    ScenePaths::from_prefix("<test>/SYN")
}

#[test]
fn frame_at_time_matches_a_linear_walk_on_non_uniform_times() {
    let mut parts = random_walk_scene("SYN", 200, 5, 1, 3).expect("valid").into_parts();
    // Irregular spacing: every third interval is 0.1 s instead of one frame period.
    let mut t = 0.0;
    for (k, f) in parts.frames.iter_mut().enumerate() {
        f.timestamp_s = t;
        t += if k % 3 == 0 { 0.1 } else { FRAME_PERIOD_S };
    }
    let scene = Scene::from_parts(parts, paths()).expect("valid");
    let linear = |time: f64, tol: f64| {
        scene
            .frames()
            .find(|f| (f.timestamp_s - time).abs() < tol)
            .map(|f| f.token)
    };
    for i in -20..1300 {
        let time = f64::from(i) * 0.0137;
        for tol in [FRAME_TIME_TOL_S, 0.02, 0.2, 1.0] {
            assert_eq!(
                scene.frame_at_time(time, tol).ok().map(|f| f.token),
                linear(time, tol),
                "t {time} tol {tol}"
            );
        }
    }
    assert!(matches!(
        scene.frame_at_time(f64::NAN, 0.1),
        Err(Error::NoFrameAtTime { .. })
    ));
    assert!(scene.frame_at_time(1e300, f64::INFINITY).is_ok());
}

#[test]
fn states_on_grid_offsets_and_validity() {
    let scene = random_walk_scene("SYN", 300, 8, 0, 4).expect("valid");
    for agent in scene.agents() {
        let chain = scene.agent_instances(agent.token).expect("chain");
        let k_first = scene.frame_index(chain[0].frame).expect("frame");
        for inst in chain.iter().step_by(7) {
            let grid = scene.states_on_grid(inst.token, 10, 10, 10).expect("grid");
            assert_eq!(grid.states.len(), 21);
            let k0 = scene.frame_index(inst.frame).expect("frame");
            assert_eq!(grid.current().expect("current").instance, inst.token);
            for (slot, state) in grid.states.iter().enumerate() {
                let k = k0 as i64 + (slot as i64 - 10) * 10;
                let exists = k >= k_first as i64 && k < (k_first + chain.len()) as i64;
                assert_eq!(state.is_some(), exists, "slot {slot} frame {k}");
                if let Some(s) = state {
                    assert_eq!(s.frame_index as i64, k);
                    let expected = chain[(k - k_first as i64) as usize];
                    assert_eq!(s.instance, expected.token);
                    assert_eq!(s.pose.position_m, expected.coords_m);
                    assert_eq!(s.signed_speed_mps, scene.signed_speed_of(expected));
                }
            }
            assert_eq!(grid.past().len(), 11);
            assert_eq!(grid.future().len(), 10);
        }
    }
}

#[test]
fn records_of_another_scene_are_rejected() {
    let mut parts = random_walk_scene("SYN", 20, 2, 1, 5).expect("valid").into_parts();
    let other = random_walk_scene("OTHER", 20, 2, 1, 5).expect("valid").into_parts();
    parts.obstacles[0].scene = other.record.token;
    match Scene::from_parts(parts.clone(), paths()) {
        Err(Error::InvalidField { field, .. }) => assert_eq!(field, "scene_token"),
        other => panic!("{other:?}"),
    }
    parts.obstacles[0].scene = parts.record.token;
    parts.agents[1].scene = other.record.token;
    assert!(matches!(
        Scene::from_parts(parts, paths()),
        Err(Error::InvalidField { .. })
    ));
}

#[test]
fn inconsistent_or_cyclic_instance_links_are_rejected() {
    let parts = random_walk_scene("SYN", 30, 1, 0, 6).expect("valid").into_parts();
    // prev that does not point back.
    let mut bad = parts.clone();
    bad.instances[3].prev = Some(bad.instances[0].token);
    assert!(matches!(
        Scene::from_parts(bad, paths()),
        Err(Error::InvalidField { .. })
    ));
    // A ring: last.next = first, first.prev = last.
    let mut ring = parts.clone();
    let n = ring.instances.len();
    let (first, last) = (ring.instances[0].token, ring.instances[n - 1].token);
    ring.instances[n - 1].next = Some(first);
    ring.instances[0].prev = Some(last);
    // (The ring gives the first instance a prev, so the walk stops there before it could loop.)
    match Scene::from_parts(ring, paths()) {
        Err(Error::InvalidField { reason, .. }) => assert!(reason.contains("not the start"), "{reason}"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn agent_chains_must_be_their_own_run_forward_and_end_at_last_instance() {
    let parts = random_walk_scene("SYN", 30, 2, 0, 8).expect("valid").into_parts();
    let field_of = |p: dlp_data::SceneParts| match Scene::from_parts(p, paths()) {
        Err(Error::InvalidField { field, reason, .. }) => (field, reason),
        other => panic!("{other:?}"),
    };
    let of_agent = |p: &dlp_data::SceneParts, k: usize| -> Vec<usize> {
        (0..p.instances.len())
            .filter(|&i| p.instances[i].agent == p.agents[k].token)
            .collect()
    };
    let (a0, a1) = (of_agent(&parts, 0), of_agent(&parts, 1));
    // first_instance of agent 0 set to agent 1's first instance.
    let mut bad = parts.clone();
    bad.agents[0].first_instance = parts.instances[a1[0]].token;
    let (field, reason) = field_of(bad);
    assert_eq!(field, "first_instance");
    assert!(reason.contains("of agent"), "{reason}");
    // first_instance set to the middle of the agent's own chain.
    let mut bad = parts.clone();
    bad.agents[0].first_instance = parts.instances[a0[3]].token;
    assert_eq!(field_of(bad).0, "first_instance");
    // last_instance set to the middle of the chain.
    let mut bad = parts.clone();
    bad.agents[0].last_instance = parts.instances[a0[3]].token;
    let (field, reason) = field_of(bad);
    assert_eq!(field, "last_instance");
    assert!(reason.contains("chain ends"), "{reason}");
    // Two consecutive instances swap frames: the chain goes back in time.
    let mut bad = parts.clone();
    let (i, j) = (a0[2], a0[3]);
    let (fi, fj) = (bad.instances[i].frame, bad.instances[j].frame);
    bad.instances[i].frame = fj;
    bad.instances[j].frame = fi;
    for f in &mut bad.frames {
        for t in &mut f.instances {
            if *t == parts.instances[i].token {
                *t = parts.instances[j].token;
            } else if *t == parts.instances[j].token {
                *t = parts.instances[i].token;
            }
        }
    }
    assert_eq!(field_of(bad).0, "frame_token");
    // A frame listing an instance whose frame_token names another frame.
    let mut bad = parts.clone();
    let stray = parts.instances[a0[5]].token;
    let other = bad
        .frames
        .iter()
        .position(|f| !f.instances.contains(&stray))
        .expect("a frame without it");
    bad.frames[other].instances.push(stray);
    let (field, reason) = field_of(bad);
    assert_eq!(field, "instances");
    assert!(reason.contains("frame_token"), "{reason}");
}

#[test]
fn frame_chain_must_cover_every_frame() {
    let mut parts = random_walk_scene("SYN", 10, 1, 0, 7).expect("valid").into_parts();
    // Cut the chain after frame 4: frames 5..9 become unreachable.
    parts.frames[4].next = None;
    assert!(matches!(
        Scene::from_parts(parts, paths()),
        Err(Error::FrameOrder { .. })
    ));
}

#[test]
fn chain_walks_equal_agent_past_and_future_on_the_fixture_scenes() {
    for name in ["FIX_0001", "FIX_0002"] {
        let prefix = format!("{}/../../fixtures/scenes/{name}", env!("CARGO_MANIFEST_DIR"));
        let mut ds = dlp_data::Dataset::new();
        let token = ds.load(prefix).expect("fixture loads");
        let scene = ds.scene(token).expect("scene");
        for inst in scene.instances() {
            assert_eq!(
                scene.instance_position(inst.token).map(|p| &scene.instances()[p].token),
                Some(&inst.token)
            );
            for steps in [0, 4, 50] {
                let want: Vec<_> = scene
                    .agent_past(inst.token, steps)
                    .expect("past")
                    .iter()
                    .map(|i| i.token)
                    .collect();
                let mut got: Vec<_> = scene
                    .walk_past(inst.token)
                    .expect("walk")
                    .take(steps + 1)
                    .map(|(_, i)| i.token)
                    .collect();
                got.reverse();
                assert_eq!(got, want, "{name} {} past {steps}", inst.token);
                let want: Vec<_> = scene
                    .agent_future(inst.token, steps)
                    .expect("future")
                    .iter()
                    .map(|i| i.token)
                    .collect();
                let got: Vec<_> = scene
                    .walk_future(inst.token)
                    .expect("walk")
                    .take(steps + 1)
                    .map(|(_, i)| i.token)
                    .collect();
                assert_eq!(got, want, "{name} {} future {steps}", inst.token);
            }
        }
    }
}

#[test]
fn frames_list_every_instance_once_and_the_record_every_agent() {
    let parts = random_walk_scene("SYN", 20, 2, 1, 9).expect("valid").into_parts();
    let err_of = |p: dlp_data::SceneParts| match Scene::from_parts(p, paths()) {
        Err(Error::InvalidField { field, reason, .. }) => (field, reason),
        other => panic!("{other:?}"),
    };
    // A frame that forgets one of its instances.
    let mut bad = parts.clone();
    let k = bad
        .frames
        .iter()
        .position(|f| !f.instances.is_empty())
        .expect("a frame with instances");
    bad.frames[k].instances.pop();
    let (field, reason) = err_of(bad);
    assert_eq!(field, "frame_token");
    assert!(reason.contains("does not list"), "{reason}");
    // A frame that lists an instance twice.
    let mut bad = parts.clone();
    let first = bad.frames[k].instances[0];
    bad.frames[k].instances.push(first);
    assert!(err_of(bad).1.contains("twice"));
    // The scene record leaves out an agent, or an obstacle.
    let mut bad = parts.clone();
    bad.record.agents.pop();
    assert_eq!(err_of(bad).0, "agents");
    let mut bad = parts.clone();
    bad.record.obstacles.pop();
    assert_eq!(err_of(bad).0, "obstacles");
}
