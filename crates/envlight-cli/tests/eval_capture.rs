//! `eval-capture` over several maps: a row that cannot be evaluated (a scan self-calibration
//! refuses, a map cannot be read) is a "failed" row naming the map, the scan and the reason; the
//! other rows still run, the summary counts it as missing its targets, and the exit status is 1.

use envlight_core::io::{encode_exr, ExrPrecision};
use envlight_core::{EnvMap, MapShape};

mod common;
use common::{fixture, run, stderr};

/// Small, fast scans: 48×36 frames, 20 at 1 frame/s, a 32² map.
const FAST: [&str; 11] = [
    "--width",
    "48",
    "--height",
    "36",
    "--fps",
    "1",
    "--duration",
    "20",
    "--size",
    "32",
    "-q",
];

/// The table's cells of the row for `map` and `mode`.
fn row<'a>(out: &'a str, map: &str, mode: &str) -> Option<Vec<&'a str>> {
    out.lines()
        .map(|l| {
            l.trim_matches('|')
                .split(" | ")
                .map(str::trim)
                .collect::<Vec<_>>()
        })
        .find(|c| c.len() == 11 && c[0] == map && c[1] == mode)
}

fn percent(cell: &str) -> f64 {
    let v = cell.split(" %").next().unwrap();
    v.parse::<f64>()
        .unwrap_or_else(|_| panic!("not a number: {cell}"))
        / 100.0
}

#[test]
fn a_failing_row_is_reported_and_the_others_still_run() {
    let dir = tempfile::tempdir().unwrap();
    // Pixel-scale noise over two decades: every camera window is textured, none is flat enough
    // for self-calibration to read its level, so it refuses.
    let noise = dir.path().join("noise.exr");
    let mut h = 1u64;
    let map = EnvMap::from_fn(MapShape::equirect(512), |_| {
        h = h
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        [if (h >> 33) & 1 == 1 { 5.0 } else { 0.05 }; 3]
    });
    std::fs::write(&noise, encode_exr(&map, ExrPrecision::F32).unwrap()).unwrap();
    let bad = dir.path().join("bad.exr");
    std::fs::write(&bad, b"hello world").unwrap();
    let venice = fixture("hdri/venice.exr");
    let mut args = vec![
        "eval-capture",
        noise.to_str().unwrap(),
        bad.to_str().unwrap(),
        venice.to_str().unwrap(),
        "--plain-ae",
    ];
    args.extend(FAST);
    let o = run(&args);
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    let err = stderr(&o);
    let ctx = format!("stdout:\n{out}\nstderr:\n{err}");
    assert_eq!(o.status.code(), Some(1), "{ctx}");

    // The failed rows: map, scan variant and the self-calibration's own reason.
    for mode in [
        "user: response from the scan",
        "plain AE, user: response from the scan",
    ] {
        let c = row(&out, "noise", mode).unwrap_or_else(|| panic!("no noise / {mode} row\n{ctx}"));
        assert!(
            c[2].starts_with("**failed**: self-calibration: only")
                && c[2].contains("flat and unsaturated"),
            "{ctx}"
        );
        assert!(c[3..].iter().all(|&x| x == "—"), "{ctx}");
        assert!(
            err.contains(&format!("noise / {mode} (self-calibration:")),
            "{ctx}"
        );
    }
    // The true-response rows of that map still ran.
    for mode in [
        "true response (reference)",
        "plain AE, true response (reference)",
    ] {
        let c = row(&out, "noise", mode).unwrap_or_else(|| panic!("no noise / {mode}\n{ctx}"));
        assert!(percent(c[2]).is_finite(), "{ctx}");
    }
    // The unreadable map is a row too, with the reader's reason.
    let c = row(&out, "bad", "(reading the map)").unwrap_or_else(|| panic!("no bad row\n{ctx}"));
    assert!(
        c[2].starts_with("**failed**: ") && c[2].contains("bad.exr"),
        "{ctx}"
    );

    // The map after them ran in full, and the summary judges its user rows by their own numbers.
    let mut met = 0;
    for mode in [
        "user: response from the scan",
        "plain AE, user: response from the scan",
    ] {
        let c = row(&out, "venice", mode).unwrap_or_else(|| panic!("no venice / {mode}\n{ctx}"));
        let light: f64 = c[7].parse().unwrap();
        let resp = percent(c[9]);
        let mut missed = Vec::new();
        if percent(c[2]) > 0.02 {
            missed.push("median");
        }
        if light > 0.5 {
            missed.push("light");
        }
        if percent(c[5]) > 0.03 {
            missed.push("irradiance");
        }
        if resp > 0.02 {
            missed.push("response");
        }
        let named = format!("venice / {mode} (");
        if missed.is_empty() {
            met += 1;
            assert!(!out.contains(&named), "{ctx}");
        } else {
            assert!(
                out.contains(&format!("{named}{})", missed.join(", "))),
                "{ctx}"
            );
        }
    }
    assert!(
        row(&out, "venice", "true response (reference)").is_some(),
        "{ctx}"
    );
    // 3 maps × 2 scans; the failed ones count as missing their targets.
    assert!(
        out.contains(&format!("Met by {met} of 6 user rows")),
        "{ctx}"
    );
    assert!(
        out.contains("noise / user: response from the scan (could not run)"),
        "{ctx}"
    );
    assert!(out.contains("bad (could not be read)"), "{ctx}");
    assert!(err.contains("3 row(s) could not be evaluated"), "{ctx}");
}

#[test]
fn a_missing_path_fails_before_any_map_runs() {
    let venice = fixture("hdri/venice.exr");
    let mut args = vec!["eval-capture", venice.to_str().unwrap(), "/no/such/map.exr"];
    args.extend(FAST);
    let o = run(&args);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("/no/such/map.exr"), "{}", stderr(&o));
    assert!(
        o.stdout.is_empty(),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
}
