//! Every shipped stack configuration is accepted by the launcher and every table by its process's own
//! parser, so `onav run configs/<any>.toml` never fails on a config we ship.

mod common;

use onav_launch::config::StackConfig;

#[test]
fn every_shipped_stack_config_parses_in_every_process() {
    let dir = common::root().join("configs");
    let mut seen = 0;
    for entry in std::fs::read_dir(&dir).expect("configs/") {
        let path = entry.expect("entry").path();
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        seen += 1;
        let stack = StackConfig::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let loop_text = toml::to_string(&stack.loop_table).expect("loop table");
        onav_rt_loop::live::LoopConfig::from_toml_str(&loop_text)
            .unwrap_or_else(|e| panic!("{} [loop]: {e}", path.display()));
        if let Some(logger) = &stack.logger {
            onav_logger::LoggerTable::from_table(logger)
                .unwrap_or_else(|e| panic!("{} [logger]: {e}", path.display()));
        }
        if let Some(ingest) = &stack.ingest {
            let text = toml::to_string(ingest).expect("ingest table");
            onav_ingest::config::IngestConfig::from_toml_str(&text)
                .unwrap_or_else(|e| panic!("{} [ingest]: {e}", path.display()));
        }
        if let Some(view) = &stack.view {
            onav_view::ViewTable::from_table(view)
                .unwrap_or_else(|e| panic!("{} [view]: {e}", path.display()));
        }
        if let Some(sim) = &stack.sim {
            let tmp = tempfile::tempdir().expect("tempdir");
            let file = tmp.path().join("sim.toml");
            std::fs::write(&file, toml::to_string(sim).expect("sim table")).expect("write");
            onav_sim::live::LiveConfig::load(&file)
                .unwrap_or_else(|e| panic!("{} [sim]: {e}", path.display()));
        }
    }
    assert!(seen >= 3, "configs/ has the sim, lab and lab-vrpn stacks");
}
