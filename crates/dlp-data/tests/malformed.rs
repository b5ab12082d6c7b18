//! Real-looking malformations of a small valid scene (FIX_0002, copied into a temp dir and edited as text): each is
//! either tolerated and recorded (dangling `prev` / `next`, as the official data builds links as frame ± 1) or a
//! typed error, and either way what is reported names the file, the token and the field.

mod common;

use std::path::PathBuf;

use dlp_data::dataset::load_scene;
use dlp_data::token::{FrameToken, InstanceToken};
use dlp_data::{CacheOutcome, CachePolicy, DanglingLink, Dataset, Error, LoadOptions, Scene, SceneParts};

const NAME: &str = "FIX_0002";

/// A token that no record of the fixture has.
const MISSING: &str = "abababababababababababababababababababab";

/// A copy of the fixture scene in a temp dir, with its records (read before any edit) to pick tokens from.
struct Copy {
    _dir: tempfile::TempDir,
    prefix: PathBuf,
    parts: SceneParts,
}

fn copy() -> Copy {
    let dir = tempfile::tempdir().expect("tempdir");
    let prefix = common::copy_scene(NAME, dir.path());
    let parts = Scene::load_json(&prefix).expect("the fixture loads").into_parts();
    Copy {
        _dir: dir,
        prefix,
        parts,
    }
}

impl Copy {
    /// The scene's file with this suffix (`_frames.json`, ...).
    fn file(&self, suffix: &str) -> PathBuf {
        self.prefix.with_file_name(format!("{NAME}{suffix}"))
    }

    /// Rewrites the file with this suffix.
    fn edit(&self, suffix: &str, f: impl FnOnce(String) -> String) {
        let path = self.file(suffix);
        let text = std::fs::read_to_string(&path).expect("read");
        std::fs::write(&path, f(text)).expect("write");
    }

    /// Agent `k`'s instances in chain order.
    fn chain(&self, k: usize) -> Vec<InstanceToken> {
        let agent = &self.parts.agents[k];
        let mut out = vec![agent.first_instance];
        while let Some(next) = self.instance(*out.last().expect("non-empty")).next {
            out.push(next);
        }
        assert_eq!(out.last(), Some(&agent.last_instance));
        out
    }

    fn instance(&self, t: InstanceToken) -> &dlp_data::types::Instance {
        self.parts.instances.iter().find(|i| i.token == t).expect("instance")
    }

    /// Removes instances from the instances file and from their frames' `instances` lists, as a track with no
    /// rows in those frames: their neighbours' links, built as frame ± 1, now point to missing instances.
    fn remove_instances(&self, gone: &[InstanceToken]) {
        self.edit("_instances.json", |mut t| {
            for &g in gone {
                t = remove_record(&t, &g.to_string());
            }
            t
        });
        self.edit("_frames.json", |mut t| {
            for &g in gone {
                t = remove_from_list(&t, &g.to_string());
            }
            t
        });
    }

    fn load(&self) -> dlp_data::Result<Scene> {
        Scene::load_json(&self.prefix)
    }
}

/// The byte range of the record keyed `key` (from its key's opening quote to its closing brace; records hold no
/// nested objects).
fn record_span(text: &str, key: &str) -> (usize, usize) {
    let start = text.find(&format!("\"{key}\": {{")).expect("record");
    let end = start + text[start..].find('}').expect("record end") + 1;
    (start, end)
}

/// Sets the link field `field` (`"next"` / `"prev"`) of the record keyed `key` to `value` (`""` for none).
fn set_link(text: &str, key: &str, field: &str, value: &str) -> String {
    let (start, end) = record_span(text, key);
    let record = &text[start..end];
    let at = record.find(&format!("\"{field}\": \"")).expect("link field") + field.len() + 5;
    let close = at + record[at..].find('"').expect("closing quote");
    let record = format!("{}{value}{}", &record[..at], &record[close..]);
    format!("{}{record}{}", &text[..start], &text[end..])
}

/// Removes the record keyed `key` and one separator.
fn remove_record(text: &str, key: &str) -> String {
    let (start, end) = record_span(text, key);
    if text[end..].starts_with(", ") {
        format!("{}{}", &text[..start], &text[end + 2..])
    } else {
        format!("{}{}", &text[..start - 2], &text[end..])
    }
}

/// Removes a token from the (one) list it appears in.
fn remove_from_list(text: &str, token: &str) -> String {
    for pattern in [
        format!("\"{token}\", "),
        format!(", \"{token}\""),
        format!("\"{token}\""),
    ] {
        if text.contains(&pattern) {
            return text.replacen(&pattern, "", 1);
        }
    }
    panic!("{token} is in no list");
}

fn strict() -> LoadOptions {
    LoadOptions {
        strict_links: true,
        ..LoadOptions::default()
    }
}

fn tok(s: &str) -> InstanceToken {
    s.parse().expect("token")
}

/// Asserts `msg` names the file (by its file name), the token and the field (as `` `field` ``).
fn names_file_token_field(msg: &str, file: &str, token: &str, field: &str) {
    assert!(msg.contains(&format!("{NAME}{file}")), "no file name in: {msg}");
    assert!(msg.contains(token), "no token {token} in: {msg}");
    assert!(msg.contains(&format!("`{field}`")), "no field `{field}` in: {msg}");
}

/// The strict-mode error for a dangling link: [`Error::DanglingToken`] naming the instances file, the instance,
/// the field and the missing target.
fn assert_strict_refuses(c: &Copy, instance: InstanceToken, field: &str, target: InstanceToken) {
    let err = load_scene(&c.prefix, &strict()).expect_err("strict_links refuses a dangling link");
    let msg = err.to_string();
    match &err {
        Error::DanglingToken {
            token,
            field: f,
            target_kind,
            target: t,
            path,
        } => {
            assert_eq!(
                (token.as_str(), f.as_str(), *target_kind, t.as_str()),
                (
                    instance.to_string().as_str(),
                    field,
                    "instance",
                    target.to_string().as_str()
                ),
                "{msg}"
            );
            assert_eq!(path, &c.file("_instances.json"), "{msg}");
        }
        other => panic!("{other:?}"),
    }
    names_file_token_field(&msg, "_instances.json", &instance.to_string(), field);
    assert!(msg.contains(&target.to_string()), "{msg}");
}

#[test]
fn a_dangling_next_is_tolerated_recorded_and_printed_with_file_token_and_field() {
    let c = copy();
    let last = *c.chain(0).last().expect("chain");
    let target = tok(MISSING);
    c.edit("_instances.json", |t| set_link(&t, &last.to_string(), "next", MISSING));
    let scene = c.load().expect("a dangling next is tolerated");
    let path = c.file("_instances.json");
    let want = DanglingLink {
        instance: last,
        field: "next",
        target,
        path: path.clone(),
    };
    assert_eq!(scene.dangling(), std::slice::from_ref(&want));
    assert_eq!(scene.dangling_links(), 1);
    assert_eq!(
        want.to_string(),
        format!(
            "{}: instance {last} field `next` points to missing instance {target} (tolerated: the track ends here)",
            path.display()
        )
    );
    names_file_token_field(
        &scene.dangling()[0].to_string(),
        "_instances.json",
        &last.to_string(),
        "next",
    );
    // The load report carries the list.
    let report = Dataset::new()
        .load_with(&c.prefix, &LoadOptions::default())
        .expect("default options tolerate it");
    assert_eq!(report.dangling, std::slice::from_ref(&want));
    // A folder load shows it to the user: the observer sees the scene, whose summary counts and names it.
    let dir = c.prefix.parent().expect("a folder");
    let name = c.prefix.file_name().expect("a name").to_string_lossy().into_owned();
    let seen = std::sync::Mutex::new(Vec::new());
    Dataset::load_named_observed(dir, std::slice::from_ref(&name), &LoadOptions::default(), &|s| {
        seen.lock().expect("lock").push(s.dangling_summary())
    })
    .expect("tolerated");
    let summary = format!("{name}: 1 instance link(s) to missing instances tolerated, the first: {want}");
    assert_eq!(seen.into_inner().expect("lock"), [Some(summary)]);
    assert_eq!(copy().load().expect("clean").dangling_summary(), None);
    assert_strict_refuses(&c, last, "next", target);
}

#[test]
fn a_dangling_prev_is_tolerated_recorded_and_printed_with_file_token_and_field() {
    let c = copy();
    let first = c.chain(1)[0];
    let target = tok(MISSING);
    c.edit("_instances.json", |t| set_link(&t, &first.to_string(), "prev", MISSING));
    let scene = c.load().expect("a dangling prev is tolerated");
    let path = c.file("_instances.json");
    assert_eq!(
        scene.dangling(),
        [DanglingLink {
            instance: first,
            field: "prev",
            target,
            path: path.clone(),
        }]
    );
    assert_eq!(
        scene.dangling()[0].to_string(),
        format!(
            "{}: instance {first} field `prev` points to missing instance {target} (tolerated: the track starts here)",
            path.display()
        )
    );
    assert_strict_refuses(&c, first, "prev", target);
}

#[test]
fn a_track_gap_as_the_official_data_builds_it_loads_with_both_ends_recorded_also_through_the_cache() {
    // The agent has no rows in three frames: the instance before the gap points `next` to the (missing) instance
    // of the frame after it, the one after the gap `prev` to that of the frame before it.
    let c = copy();
    let chain = c.chain(0);
    c.remove_instances(&chain[5..8]);
    let path = c.file("_instances.json");
    let want = [
        DanglingLink {
            instance: chain[4],
            field: "next",
            target: chain[5],
            path: path.clone(),
        },
        DanglingLink {
            instance: chain[8],
            field: "prev",
            target: chain[7],
            path: path.clone(),
        },
    ];
    let scene = c.load().expect("a gap with dangling ends is tolerated");
    assert_eq!(scene.dangling(), want);
    assert_eq!(scene.dangling_links(), 2);
    let walked: Vec<_> = scene
        .agent_instances(scene.agents()[0].token)
        .expect("chain")
        .iter()
        .map(|i| i.token)
        .collect();
    assert_eq!(walked, chain[..5], "the chain ends at the gap");
    // The cache keeps the list: rebuilt, then a hit with the same links (and strict mode refuses the hit too).
    let cached = LoadOptions {
        cache: CachePolicy::Beside,
        ..LoadOptions::default()
    };
    let (rebuilt, outcome) = load_scene(&c.prefix, &cached).expect("rebuild");
    assert!(matches!(outcome, CacheOutcome::Rebuilt(_)), "{outcome:?}");
    assert_eq!(rebuilt.dangling(), want);
    let (hit, outcome) = load_scene(&c.prefix, &cached).expect("hit");
    assert_eq!(outcome, CacheOutcome::Hit);
    assert_eq!(hit.dangling(), want);
    let err = load_scene(
        &c.prefix,
        &LoadOptions {
            strict_links: true,
            ..cached
        },
    )
    .expect_err("strict refuses a cached scene with dangling links");
    names_file_token_field(&err.to_string(), "_instances.json", &chain[4].to_string(), "next");
}

#[test]
fn a_track_gap_linked_across_is_an_error_naming_the_instance_field_next_and_the_frames_skipped() {
    for skipped in [1usize, 3] {
        let c = copy();
        let chain = c.chain(0);
        let (before, after) = (chain[4], chain[5 + skipped]);
        c.remove_instances(&chain[5..5 + skipped]);
        c.edit("_instances.json", |t| {
            let t = set_link(&t, &before.to_string(), "next", &after.to_string());
            set_link(&t, &after.to_string(), "prev", &before.to_string())
        });
        let err = c.load().expect_err("links across a gap");
        let msg = err.to_string();
        let reason = invalid_field(&err, &before.to_string(), "next", &c.file("_instances.json"));
        let plural = if skipped == 1 { "" } else { "s" };
        assert!(reason.contains(&format!("skips {skipped} frame{plural} ")), "{msg}");
        assert!(reason.contains(&after.to_string()), "{msg}");
        names_file_token_field(&msg, "_instances.json", &before.to_string(), "next");
    }
}

#[test]
fn a_key_listed_twice_in_a_keyed_file_names_file_token_and_key_field() {
    let c = copy();
    let chain = c.chain(0);
    for (file, field, key) in [
        ("_frames.json", "frame_token", c.parts.frames[5].token.to_string()),
        ("_instances.json", "instance_token", chain[3].to_string()),
        ("_agents.json", "agent_token", c.parts.agents[1].token.to_string()),
        (
            "_obstacles.json",
            "obstacle_token",
            c.parts.obstacles[0].token.to_string(),
        ),
    ] {
        let c = copy();
        c.edit(file, |t| {
            let (start, end) = record_span(&t, &key);
            format!("{}, {}", &t[..end], &t[start..])
        });
        let err = c.load().expect_err("a key listed twice");
        let msg = err.to_string();
        match &err {
            Error::DuplicateToken { token, field: f, path } => {
                assert_eq!((token.as_str(), *f), (key.as_str(), field), "{msg}");
                assert_eq!(path, &c.file(file), "{msg}");
            }
            other => panic!("{file}: {other:?}"),
        }
        names_file_token_field(&msg, file, &key, field);
    }
}

#[test]
fn an_instance_listed_twice_in_a_frame_names_the_frames_file_the_frame_and_field_instances() {
    let c = copy();
    let frame = &c.parts.frames[6];
    let (frame_tok, listed) = (frame.token.to_string(), frame.instances[0].to_string());
    c.edit("_frames.json", |t| {
        let (start, end) = record_span(&t, &frame_tok);
        let record = t[start..end].replacen(&format!("\"{listed}\""), &format!("\"{listed}\", \"{listed}\""), 1);
        format!("{}{record}{}", &t[..start], &t[end..])
    });
    let err = c.load().expect_err("an instance listed twice");
    let msg = err.to_string();
    let reason = invalid_field(&err, &frame_tok, "instances", &c.file("_frames.json"));
    assert!(reason.contains(&listed) && reason.contains("twice"), "{msg}");
    names_file_token_field(&msg, "_frames.json", &frame_tok, "instances");
}

#[test]
fn two_instances_of_one_agent_in_one_frame_name_the_instances_file_the_instance_and_field_frame_token() {
    // A second record for the agent in one frame (a copy under a new token, links and all), placed after or
    // before the original in the file, listed in the frame or not.
    for (copy_after, listed) in [(true, true), (false, true), (true, false)] {
        let c = copy();
        let orig = c.chain(0)[6];
        let inst = c.instance(orig);
        let (agent, frame): (String, FrameToken) = (inst.agent.to_string(), inst.frame);
        let extra = MISSING;
        c.edit("_instances.json", |t| {
            let (start, end) = record_span(&t, &orig.to_string());
            let dup = t[start..end].replace(&orig.to_string(), extra);
            if copy_after {
                format!("{}, {dup}{}", &t[..end], &t[end..])
            } else {
                format!("{}{dup}, {}", &t[..start], &t[start..])
            }
        });
        if listed {
            c.edit("_frames.json", |t| {
                t.replacen(&format!("\"{orig}\""), &format!("\"{orig}\", \"{extra}\""), 1)
            });
        }
        let err = c.load().expect_err("two instances of one agent in one frame");
        let msg = err.to_string();
        let case = format!("copy after: {copy_after}, listed: {listed}: {msg}");
        match &err {
            Error::InvalidField { token, field, path, .. } => {
                assert_eq!(field, "frame_token", "{case}");
                assert_eq!(path, &c.file("_instances.json"), "{case}");
                // The later record of the two in the file is the one at fault.
                let later = if copy_after || !listed {
                    extra.to_owned()
                } else {
                    orig.to_string()
                };
                assert_eq!(token, &later, "{case}");
            }
            other => panic!("{case}: {other:?}"),
        }
        names_file_token_field(&msg, "_instances.json", extra, "frame_token");
        if listed {
            // Both records, the agent and the frame are named.
            for named in [orig.to_string(), agent.clone(), frame.to_string()] {
                assert!(msg.contains(&named), "{case}");
            }
        }
    }
}

#[test]
fn the_shipped_fixtures_have_no_dangling_links_and_load_strictly() {
    let dir = common::fixtures().join("scenes");
    let ds = Dataset::load_dir(&dir, &strict()).expect("the fixtures load with strict_links");
    for scene in ds.scenes() {
        assert!(scene.dangling().is_empty(), "{}", scene.name());
    }
}

/// Asserts that `err` is an [`Error::InvalidField`] of record `want_token`, field `want_field`, in the file
/// `want_path`, and returns its reason.
fn invalid_field(err: &Error, want_token: &str, want_field: &str, want_path: &std::path::Path) -> String {
    match err {
        Error::InvalidField {
            token,
            field,
            reason,
            path,
        } => {
            assert_eq!((token.as_str(), field.as_str()), (want_token, want_field), "{err}");
            assert_eq!(path, want_path, "{err}");
            reason.clone()
        }
        other => panic!("expected InvalidField, got {other:?}"),
    }
}
