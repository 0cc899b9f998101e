//! `tactile demo`: in the realistic world the shipped policy reaches as
//! many (robot, goal) pairs as measured (12 of 12; 5 of 12 with the models
//! before the shipped recipe, docs/src/training.md), its paths
//! no further from straight than measured (with a margin), and the demo
//! writes its tables (read back: each chart has its own table's numbers)
//! and pictures.

use std::process::Command;

#[test]
fn the_shipped_policy_reaches_all_twelve_goals() {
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
    // The demo runs in simulated time from fixed seeds: the same count
    // every run (12/12, 2026-12-18, the shipped recipe's model).
    assert_eq!(successes, 12, "{successes}/12 goals reached");
    let row = &report["tables"][0];
    assert_eq!(row["successes"].as_u64(), Some(successes as u64));
    for cell in row["cells"].as_array().unwrap() {
        let embodiment = cell["embodiment"].as_str().unwrap();
        let (_, measured) = FRECHET_MM.iter().find(|c| c.0 == embodiment).unwrap();
        let mean = cell["frechet_mm_mean"].as_f64().unwrap();
        assert!(
            mean < 1.5 * measured && mean > 0.0,
            "{embodiment}: Fréchet distance {mean:.1} mm, measured {measured} mm"
        );
    }
    for robot in ["panda", "gantry3d", "lbr_med", "duaro1"] {
        let svg = std::fs::read_to_string(dir.join(format!("trajectories_{robot}.svg"))).unwrap();
        assert!(svg.contains("<svg") && svg.contains("<polyline"), "{robot}");
    }
    let svg = std::fs::read_to_string(dir.join("tables.svg")).unwrap();
    check_tables_svg(&svg, &report["tables"]);
    std::fs::remove_dir_all(dir).ok();
}

/// Table I's means (mm) as measured in the realistic world (2026-12-18,
/// the shipped recipe's model; the models before it 88.4, 99.8, 80.5,
/// 83.8); the bound is 1.5x.
const FRECHET_MM: [(&str, f64); 4] = [
    ("lbr_med", 6.0),
    ("panda", 8.5),
    ("gantry3d", 6.0),
    ("duaro1", 10.3),
];

/// The robots as the tables name them, by embodiment.
const COLUMNS: [(&str, &str); 4] = [
    ("lbr_med", "LBR Med"),
    ("panda", "Panda"),
    ("gantry3d", "3D Gantry"),
    ("duaro1", "duAro1"),
];

/// tables.svg read back: Table I's chart has the report's Fréchet
/// distances, Table II's its success rates, a bar per method and robot,
/// and every robot named under each chart.
fn check_tables_svg(svg: &str, tables: &serde_json::Value) {
    let doc = roxmltree::Document::parse(svg).expect("tables.svg is well-formed XML");
    let rows = tables.as_array().unwrap();
    for (id, field, scale) in [
        ("table-1", "frechet_mm_mean", 1.0),
        ("table-2", "success_rate", 100.0),
    ] {
        let chart = doc
            .descendants()
            .find(|n| n.attribute("id") == Some(id))
            .unwrap_or_else(|| panic!("no chart {id}"));
        let named: Vec<&str> = chart
            .descendants()
            .filter(|n| n.attribute("class") == Some("robot"))
            .filter_map(|n| n.text())
            .collect();
        assert_eq!(named, COLUMNS.map(|c| c.1), "{id}: robots on the x axis");
        let bars: Vec<_> = chart
            .descendants()
            .filter(|n| n.attribute("class") == Some("bar"))
            .collect();
        assert_eq!(
            bars.len(),
            rows.len() * 4,
            "{id}: one bar per method and robot"
        );
        for row in rows {
            let method = row["method"].as_str().unwrap();
            for cell in row["cells"].as_array().unwrap() {
                let embodiment = cell["embodiment"].as_str().unwrap();
                let robot = COLUMNS.iter().find(|c| c.0 == embodiment).unwrap().1;
                let want = cell[field].as_f64().unwrap() * scale;
                let bar = bars
                    .iter()
                    .find(|b| {
                        b.attribute("data-method") == Some(method)
                            && b.attribute("data-robot") == Some(robot)
                    })
                    .unwrap_or_else(|| panic!("{id}: no bar for {method} on {robot}"));
                let got: f64 = bar.attribute("data-value").unwrap().parse().unwrap();
                assert!(
                    (got - want).abs() < 1e-9,
                    "{id} {method} {robot}: {got} is not the report's {field} {want}"
                );
            }
        }
    }
}
