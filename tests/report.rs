//! `rcaapf report --size tiny` through the library: every section and figure is written, each
//! figure is an SVG with its axis labels, and the README's results block is rewritten between
//! its markers with the rest of the README unchanged.

mod common;

use common::{plans_dir, scratch_dir};
use rcaapf::report::markdown::{README_BEGIN, README_END};
use rcaapf::report::{generate, ReportConfig, Size};

const SECTIONS: [&str; 6] = [
    "## Table 1: planner success by obstacle count",
    "## Table 2: detection delay",
    "## Fault campaign: full missions under drawn GPS faults",
    "## Figures 5, 10, 11 and 12: one seeded flight",
    "## Localization: RMSE against the Cramer-Rao bound",
    "## Planner against the shortest path",
];

/// Each figure and the axis labels it must carry.
const FIGURES: [(&str, [&str; 2]); 12] = [
    ("table1_success.svg", ["(count)", "(%)"]),
    ("faults_delay.svg", ["fault onset (s", "(%)"]),
    ("fig11_no_fault.svg", ["east (m)", "north (m)"]),
    ("fig12a_no_recovery.svg", ["east (m)", "north (m)"]),
    ("fig12b_recovery.svg", ["east (m)", "north (m)"]),
    ("fig5_rss.svg", ["time (s)", "(dBm)"]),
    ("fig10_rss_fixes.svg", ["east (m)", "north (m)"]),
    ("position_error.svg", ["time (s)", "error (m)"]),
    ("localize_crlb.svg", ["(dB)", "RMSE (m)"]),
    ("plan_length_ratio.svg", ["(count)", "shortest length"]),
    ("fig9_25_obstacles.svg", ["east (m)", "north (m)"]),
    ("fig9_75_obstacles.svg", ["east (m)", "north (m)"]),
];

#[test]
fn a_tiny_report_writes_every_section_figure_and_the_readme_block() {
    let dir = scratch_dir("report");
    let before = format!(
        "# Title\n\nText above.\n\n{README_BEGIN}\nold generated line\n{README_END}\n\nText below.\n"
    );
    let readme = dir.join("README.md");
    std::fs::write(&readme, &before).unwrap();
    let out = dir.join("docs");
    let summary = generate(&ReportConfig {
        size: Size::Tiny,
        seed: 1,
        out_dir: out.clone(),
        readme: Some(readme.clone()),
        plans_dir: plans_dir(),
    })
    .expect("the tiny report runs");
    assert!(summary.wall_s > 0.0);

    let page = std::fs::read_to_string(out.join("results.md")).unwrap();
    for s in SECTIONS {
        assert!(page.contains(s), "results.md lacks {s:?}");
    }
    // Each section states its size and its command.
    assert!(
        page.matches("Size `tiny`").count() >= SECTIONS.len(),
        "{page}"
    );
    for cmd in [
        "rcaapf campaign table1 --runs",
        "rcaapf campaign faults --runs",
        "rcaapf bench detect",
        "rcaapf fly --scenario mission_plans/fig12.toml --seed 1",
        "rcaapf bench localize",
        "rcaapf bench plan",
    ] {
        assert!(page.contains(cmd), "results.md lacks {cmd:?}");
    }
    for p in [
        "98 / 85 / 74.5 / 60 / 50 %",
        "10.45 s",
        "16.32 s",
        "CRLB",
        "Wilson",
    ] {
        assert!(page.contains(p), "results.md lacks {p:?}");
    }
    for (file, labels) in FIGURES {
        let path = out.join("figures").join(file);
        let svg =
            std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(
            svg.starts_with("<svg") && svg.len() > 1000,
            "{file} is not an SVG"
        );
        for l in labels {
            assert!(svg.contains(l), "{file} lacks the axis label {l:?}");
        }
        assert!(
            page.contains(&format!("figures/{file}")),
            "results.md does not show {file}"
        );
    }

    let after = std::fs::read_to_string(&readme).unwrap();
    let (head, rest) = after.split_once(&format!("{README_BEGIN}\n")).unwrap();
    let (block, tail) = rest.split_once(&format!("{README_END}\n")).unwrap();
    assert_eq!(head, "# Title\n\nText above.\n\n");
    assert_eq!(tail, "\nText below.\n");
    assert!(!block.contains("old generated line"));
    for p in [
        "| quantity | ours | paper | physical limit | measured by |",
        "98 / 85 / 74.5 / 60 / 50 %",
        "10.45 s",
        "docs/results.md",
    ] {
        assert!(block.contains(p), "the README block lacks {p:?}:\n{block}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
