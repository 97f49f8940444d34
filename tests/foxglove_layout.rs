//! The shipped Foxglove layout (configs/foxglove/onav.json) fits the trial file and the live
//! view alike: every panel of its tree is configured, and every message path names a topic of
//! the logger's channel table and a field its `ros2msg` schema has (so a panel never stays empty
//! because of a typo, live or recorded).

mod common;

use onav_logger::schema::Channel;
use serde_json::Value;

/// The panel ids of a layout tree.
fn panels(node: &Value, out: &mut Vec<String>) {
    match node {
        Value::String(id) => out.push(id.clone()),
        Value::Object(split) => {
            for key in ["first", "second"] {
                panels(&split[key], out);
            }
        }
        other => panic!("not a layout node: {other}"),
    }
}

/// Every message path (`/topic.field...`) and topic in a panel's config.
fn paths(config: &Value, out: &mut Vec<String>) {
    match config {
        Value::Object(map) => {
            for (k, v) in map {
                match (k.as_str(), v) {
                    ("value" | "path" | "topicPath", Value::String(p)) if p.starts_with('/') => {
                        out.push(p.clone())
                    }
                    _ => paths(v, out),
                }
            }
        }
        Value::Array(items) => items.iter().for_each(|v| paths(v, out)),
        _ => {}
    }
}

/// The field names of a schema's top-level message.
fn fields(schema: &str) -> Vec<&str> {
    schema
        .split("\n====")
        .next()
        .unwrap_or("")
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#') && !l.contains('='))
        .filter_map(|l| l.split_whitespace().nth(1))
        .collect()
}

#[test]
fn the_layout_names_only_topics_and_fields_the_trial_file_has() {
    let path = common::root().join("configs/foxglove/onav.json");
    let layout: Value =
        serde_json::from_str(&std::fs::read_to_string(&path).expect("layout")).expect("JSON");
    let configs = layout["configById"].as_object().expect("configById");
    let mut ids = Vec::new();
    panels(&layout["layout"], &mut ids);
    assert!(ids.len() >= 5, "{ids:?}");
    for id in &ids {
        assert!(configs.contains_key(id), "panel {id} has no config");
    }
    let mut all = Vec::new();
    for config in configs.values() {
        paths(config, &mut all);
    }
    // The 3D panel's topics are keys, not values.
    let scene = &configs["3D!onav-scene"];
    all.extend(scene["topics"].as_object().expect("topics").keys().cloned());
    assert!(!all.is_empty());
    for p in &all {
        let (topic, field) = match Channel::ALL.iter().find(|c| p.starts_with(c.topic())) {
            Some(c) => (*c, p[c.topic().len()..].trim_start_matches('.')),
            None => panic!("{p}: not a topic of the trial file"),
        };
        let field = field.split(['.', '[']).next().unwrap_or("");
        if !field.is_empty() {
            assert!(
                fields(topic.schema_text()).contains(&field),
                "{p}: {} has no field {field:?} ({:?})",
                topic.schema_name(),
                fields(topic.schema_text())
            );
        }
    }
    // What the issue asks the layout to show.
    for want in [
        "/onav/control/state.tanh_z",
        "/onav/control/state.u",
        "/onav/control/state.u_star",
        "/onav/robot/cmd.v",
        "/onav/control/state.mode",
        "/onav/control/state.focal_id",
        "/onav/control/timing.lateness_ns",
        "/onav/control/goal",
    ] {
        assert!(all.iter().any(|p| p == want), "{want} not shown");
    }
    assert_eq!(
        scene["followTf"], "world",
        "the 3D panel is in the /tf parent frame"
    );
}
