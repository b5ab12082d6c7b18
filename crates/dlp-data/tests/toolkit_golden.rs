//! Every toolkit API function against what the official Python toolkit returned on the fixture scenes
//! (`fixtures/scenes/golden.json`, made by `fixtures/tools/make_goldens.py`).

mod common;

use dlp_data::lot::Lot;
use dlp_data::token::{FrameToken, InstanceToken, SceneToken};
use dlp_data::types::AgentType;
use dlp_data::{Dataset, LOCATION_EXCLUDED_TYPES, STATIC_THRESHOLD_MPS};
use glam::DVec2;
use serde_json::Value;

fn golden() -> Value {
    let text = std::fs::read_to_string(common::fixtures().join("scenes/golden.json")).expect("golden.json");
    serde_json::from_str(&text).expect("golden parses")
}

fn dataset(g: &Value) -> Dataset {
    let mut ds = Dataset::new();
    for name in g["load_order"].as_array().expect("load_order") {
        ds.load(common::scene_prefix(name.as_str().expect("name")))
            .expect("fixture loads");
    }
    ds
}

fn tok<T: std::str::FromStr>(v: &Value) -> T
where
    T::Err: std::fmt::Debug,
{
    v.as_str().expect("token string").parse().expect("valid token")
}

fn toks(v: &Value) -> Vec<String> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|t| t.as_str().expect("str").to_owned())
        .collect()
}

fn cases<'a>(g: &'a Value, key: &str) -> &'a Vec<Value> {
    let v = g[key].as_array().unwrap_or_else(|| panic!("golden `{key}` missing"));
    assert!(!v.is_empty(), "golden `{key}` is empty");
    v
}

#[test]
fn list_scenes_and_counts() {
    let g = golden();
    let ds = dataset(&g);
    let listed: Vec<String> = ds.list_scenes().iter().map(|t| t.to_string()).collect();
    assert_eq!(listed, toks(&g["list_scenes"]));
    for (scene_tok, c) in g["counts"].as_object().expect("counts") {
        let s = ds
            .scene(scene_tok.parse::<SceneToken>().expect("token"))
            .expect("scene");
        assert_eq!(s.frame_count() as u64, c["frames"].as_u64().expect("n"));
        assert_eq!(s.agents().len() as u64, c["agents"].as_u64().expect("n"));
        assert_eq!(s.instances().len() as u64, c["instances"].as_u64().expect("n"));
        assert_eq!(s.obstacles().len() as u64, c["obstacles"].as_u64().expect("n"));
    }
}

#[test]
fn frame_at_time() {
    let g = golden();
    let ds = dataset(&g);
    for c in cases(&g, "frame_at_time") {
        let s = ds.scene(tok(&c["scene"])).expect("scene");
        let t = c["t"].as_f64().expect("t");
        let tol = c["tol"].as_f64().expect("tol");
        let got = s.frame_at_time(t, tol).ok().map(|f| f.token.to_string());
        assert_eq!(got.as_deref(), c["frame"].as_str(), "t = {t}, tol = {tol}");
    }
}

#[test]
fn agent_instances() {
    let g = golden();
    let ds = dataset(&g);
    for (agent, expected) in g["agent_instances"].as_object().expect("object") {
        let (s, a) = ds.agent(agent.parse().expect("token")).expect("agent");
        let got: Vec<String> = s
            .agent_instances(a.token)
            .expect("chain")
            .iter()
            .map(|i| i.token.to_string())
            .collect();
        assert_eq!(got, toks(expected), "agent {agent}");
    }
}

#[test]
fn agent_and_frame_timelines() {
    let g = golden();
    let ds = dataset(&g);
    for key in ["agent_future", "agent_past"] {
        for c in cases(&g, key) {
            let t: InstanceToken = tok(&c["instance"]);
            let k = c["timesteps"].as_u64().expect("k") as usize;
            let (s, _) = ds.instance(t).expect("instance");
            let got = if key == "agent_future" {
                s.agent_future(t, k)
            } else {
                s.agent_past(t, k)
            };
            let got: Vec<String> = got.expect("timeline").iter().map(|i| i.token.to_string()).collect();
            assert_eq!(got, toks(&c["result"]), "{key} {t} k={k}");
        }
    }
    for key in ["future_frames", "past_frames"] {
        for c in cases(&g, key) {
            let t: FrameToken = tok(&c["frame"]);
            let k = c["timesteps"].as_u64().expect("k") as usize;
            let (s, _) = ds.frame(t).expect("frame");
            let got = if key == "future_frames" {
                s.future_frames(t, k)
            } else {
                s.past_frames(t, k)
            };
            let got: Vec<String> = got.expect("timeline").iter().map(|f| f.token.to_string()).collect();
            assert_eq!(got, toks(&c["result"]), "{key} {t} k={k}");
        }
    }
}

#[test]
fn signed_speed_bit_for_bit() {
    let g = golden();
    let ds = dataset(&g);
    let all = g["signed_speed"].as_object().expect("object");
    let total: usize = ds.scenes().iter().map(|s| s.instances().len()).sum();
    assert_eq!(all.len(), total, "golden covers every instance");
    for (t, v) in all {
        let (s, _) = ds.instance(t.parse().expect("token")).expect("instance");
        let got = s.signed_speed(t.parse().expect("token")).expect("speed");
        let want = v.as_f64().expect("f64");
        assert_eq!(got.to_bits(), want.to_bits(), "instance {t}: {got} vs {want}");
    }
}

#[test]
fn future_traj() {
    let g = golden();
    let ds = dataset(&g);
    for c in cases(&g, "future_traj") {
        let t: InstanceToken = tok(&c["instance"]);
        let thr = c["static_thres"].as_f64().expect("thr");
        let (s, _) = ds.instance(t).expect("instance");
        let got = s.future_traj(t, thr).expect("traj");
        let want: Vec<[f64; 4]> = serde_json::from_value(c["traj"].clone()).expect("rows");
        assert_eq!(got.len(), want.len(), "{t} thr {thr}");
        for (a, b) in got.iter().zip(&want) {
            for (x, y) in a.iter().zip(b) {
                assert_eq!(x.to_bits(), y.to_bits(), "{t} thr {thr}: {a:?} vs {b:?}");
            }
        }
    }
}

#[test]
fn inst_mode_single_and_per_agent() {
    let g = golden();
    let ds = dataset(&g);
    let lot = Lot::dlp();
    let modes = g["inst_mode"].as_object().expect("object");
    let mut seen = std::collections::BTreeSet::new();
    for (t, m) in modes {
        let t: InstanceToken = t.parse().expect("token");
        let (s, _) = ds.instance(t).expect("instance");
        let got = s.inst_mode(t, &lot, STATIC_THRESHOLD_MPS).expect("mode");
        assert_eq!(got.as_str(), m.as_str().expect("str"), "instance {t}");
        seen.insert(got.as_str());
    }
    assert_eq!(seen.len(), 4, "the fixtures exercise all four modes: {seen:?}");
    for s in ds.scenes() {
        for a in s.agents() {
            for (t, m) in s.agent_modes(a.token, &lot, STATIC_THRESHOLD_MPS).expect("modes") {
                assert_eq!(
                    m.as_str(),
                    modes[&t.to_string()].as_str().expect("str"),
                    "agent_modes {t}"
                );
            }
        }
    }
}

#[test]
fn inst_at_location() {
    let g = golden();
    let ds = dataset(&g);
    for c in cases(&g, "inst_at_location") {
        let f: FrameToken = tok(&c["frame"]);
        let p: [f64; 2] = serde_json::from_value(c["coords"].clone()).expect("coords");
        let exclude: Vec<AgentType> = match &c["exclude_types"] {
            Value::Null => LOCATION_EXCLUDED_TYPES.to_vec(),
            v => v
                .as_array()
                .expect("list")
                .iter()
                .map(|s| AgentType::parse(s.as_str().expect("str")))
                .collect(),
        };
        let (s, _) = ds.frame(f).expect("frame");
        let got = s
            .inst_at_location(f, DVec2::from(p), &exclude)
            .expect("query")
            .map(|i| i.token.to_string());
        assert_eq!(
            got.as_deref(),
            c["result"].as_str(),
            "frame {f} at {p:?} excluding {exclude:?}"
        );
    }
}
