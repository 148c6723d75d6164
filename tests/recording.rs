//! The rerun recording of `engrave run --rerun` (cargo feature `rerun`):
//! written, read back, and holding every entity.
#![cfg(feature = "rerun")]

use std::collections::BTreeSet;

#[test]
fn the_recording_reads_back_with_every_entity() {
    let dir = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_engrave"))
        .args(["run", "--raster", "24x16", "--overscan", "4", "--iters", "4", "--out", "job", "-q"])
        .args(["--rerun", "job.rrd"])
        .current_dir(dir.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let file = std::fs::File::open(dir.path().join("job.rrd")).unwrap();
    let bundle = rerun::external::re_entity_db::StoreBundle::from_rrd(std::io::BufReader::new(file)).unwrap();
    let paths: BTreeSet<String> =
        bundle.recordings().flat_map(|db| db.entity_paths().into_iter().map(|p| p.to_string())).collect();
    for want in [
        "/workpiece",
        "/toolpath",
        "/robot/links",
        "/robot/tool",
        "/joints/q/fr3_joint1",
        "/joints/qd/fr3_joint4",
        "/joints/qdd/fr3_joint7",
        "/joints/qddd/fr3_joint7",
    ] {
        assert!(paths.contains(want), "{want} missing from {paths:?}");
    }
}
