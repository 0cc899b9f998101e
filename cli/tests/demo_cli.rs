//! `tactile demo`: the shipped policy reaches at least 10 of the 12
//! (robot, goal) pairs within the paper's 15 % tolerance, and the demo
//! writes its tables and pictures.

use std::process::Command;

#[test]
fn the_shipped_policy_reaches_ten_of_twelve_goals() {
    let dir = std::env::temp_dir().join(format!("tactile-demo-{}", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_tactile"))
        .args(["demo", "--no-baselines", "--out", dir.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("Table I.") && text.contains("Table II."),
        "{text}"
    );
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    let trials = report["trials"].as_array().unwrap();
    assert_eq!(trials.len(), 12);
    let successes = trials.iter().filter(|t| t["success"] == true).count();
    eprintln!("{text}");
    assert!(successes >= 10, "{successes}/12 goals reached");
    let row = &report["tables"][0];
    assert_eq!(row["successes"].as_u64(), Some(successes as u64));
    for robot in ["panda", "gantry3d", "lbr_med", "duaro1"] {
        let svg = std::fs::read_to_string(dir.join(format!("trajectories_{robot}.svg"))).unwrap();
        assert!(svg.contains("<svg") && svg.contains("<polyline"), "{robot}");
    }
    assert!(
        std::fs::read_to_string(dir.join("tables.svg"))
            .unwrap()
            .contains("<rect")
    );
    std::fs::remove_dir_all(dir).ok();
}
