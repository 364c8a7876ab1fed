//! The harness's report: the paper's table and the view sweep (markdown), the
//! per-object CSV, `summary.json` and `report.md`.

use std::path::Path;

use crate::harness::{EvalReport, EvalSpec, Row};
use crate::{ferr, EvalError};

fn label(method: &str) -> String {
    match method {
        "msa" => "MSA".into(),
        "gat" => "GAT".into(),
        "full" => "w/o MSA (full attention)".into(),
        "hull" => "proximity hull (no learning)".into(),
        m => m.into(),
    }
}

/// The paper's Table 1 (docs/metrics.md): rows per setting, CD / EMD / Av. surf. err.
const PAPER: &[(&str, usize, f64, f64, f64)] = &[
    ("full", 64, 0.0820, 0.0985, 0.0217),
    ("gat", 64, 0.0185, 0.0693, 0.0158),
    ("msa", 64, 0.0078, 0.0495, 0.0071),
    ("msa", 8, 0.0286, 0.1932, 0.0458),
    ("msa", 16, 0.0169, 0.1536, 0.0301),
    ("msa", 32, 0.0098, 0.0506, 0.0103),
    ("msa", 96, 0.0077, 0.0466, 0.0073),
    ("msa", 128, 0.0079, 0.0493, 0.0074),
];

/// The summary table as Markdown: ours in TouchSDF's [-1, 1] units, the same in
/// unit-cube units (squared distances ÷ 4, distances ÷ 2), and the paper's figures
/// (which read sensibly only in unit-cube units, docs/metrics.md).
pub fn table_markdown(r: &EvalReport) -> String {
    let mut s = String::new();
    s += "| setting | objects (failed) | CD-L2² | EMD | Av. surf. err. | unit cube: CD / EMD / surf. | paper: CD / EMD / surf. |\n";
    s += "|---|---|---|---|---|---|---|\n";
    let mut rows: Vec<&Row> = r.rows.iter().collect();
    // Ablation at V = 64 first, then the view sweep, then the rest.
    let order = |x: &Row| -> (usize, usize, usize) {
        let m = match x.method.as_str() {
            "hull" => 0,
            "full" => 1,
            "gat" => 2,
            "msa" => 3,
            _ => 4,
        };
        (usize::from(x.views != 64), m, x.views)
    };
    rows.sort_by_key(|x| order(x));
    for x in rows {
        let paper = PAPER
            .iter()
            .find(|p| p.0 == x.method && p.1 == x.views)
            .map_or("–".to_string(), |p| {
                format!("{:.4} / {:.4} / {:.4}", p.2, p.3, p.4)
            });
        s += &format!(
            "| {}, V = {} | {} ({}) | {:.4} | {:.4} | {:.4} | {:.4} / {:.4} / {:.4} | {} |\n",
            label(&x.method),
            x.views,
            x.objects,
            x.failures,
            x.cd_l2,
            x.emd,
            x.surface_error,
            x.cd_l2 / 4.0,
            x.emd / 2.0,
            x.surface_error / 2.0,
            paper
        );
    }
    let f = &r.floor;
    s += &format!(
        "| sampling floor (truth vs a resampling of itself) | {} | {:.4} | {:.4} | {:.4} | {:.4} / {:.4} / {:.4} | – |\n",
        f.objects,
        f.cd_l2,
        f.emd,
        f.surface_error,
        f.cd_l2 / 4.0,
        f.emd / 2.0,
        f.surface_error / 2.0
    );
    s
}

/// CD-L2² by method (rows) and V (columns), for all objects and for each source.
pub fn sweep_markdown(r: &EvalReport) -> String {
    let mut views: Vec<usize> = r.rows.iter().map(|x| x.views).collect();
    views.sort_unstable();
    views.dedup();
    let mut methods: Vec<&str> = Vec::new();
    for x in &r.rows {
        if !methods.contains(&x.method.as_str()) {
            methods.push(&x.method);
        }
    }
    let mut s = String::new();
    let groups = std::iter::once(("all", r.objects.len(), &r.rows, &r.floor)).chain(
        r.by_source
            .iter()
            .map(|g| (g.source.as_str(), g.objects, &g.rows, &g.floor)),
    );
    for (source, objects, rows, floor) in groups {
        s += &format!("\nCD-L2² by V, {source} ({objects} objects):\n\n");
        s += &method_by_view(&methods, &views, rows, |x| format!("{:.4}", x.cd_l2));
        s += &format!(
            "| sampling floor | {:.4} |{}\n",
            floor.cd_l2,
            " |".repeat(views.len().saturating_sub(1))
        );
    }
    // One piece or many: a one-part object should come back as one component.
    s +=
        "\nPieces by V, all objects (mean components / mean share of the area in the largest):\n\n";
    s += &method_by_view(&methods, &views, &r.rows, |x| {
        format!("{:.1} / {:.0} %", x.components, 100.0 * x.largest_component)
    });
    s
}

/// A markdown table with a row per method and a column per V, `cell` filling each
/// entry that has results (– where every object failed or none ran).
fn method_by_view(
    methods: &[&str],
    views: &[usize],
    rows: &[Row],
    cell: impl Fn(&Row) -> String,
) -> String {
    let mut s = String::from("| method |");
    for v in views {
        s += &format!(" V = {v} |");
    }
    s += "\n|---|";
    s += &"---|".repeat(views.len());
    s += "\n";
    for m in methods {
        s += &format!("| {} |", label(m));
        for v in views {
            match rows.iter().find(|x| x.method == *m && x.views == *v) {
                Some(x) if x.failures < x.objects => s += &format!(" {} |", cell(x)),
                _ => s += " – |",
            }
        }
        s += "\n";
    }
    s
}

/// Per-object results as CSV.
pub fn results_csv(r: &EvalReport) -> String {
    let mut w = csv::Writer::from_writer(Vec::new());
    let header = [
        "method",
        "views",
        "object",
        "cd_l2",
        "cd_l1",
        "emd",
        "surface_error",
        "fscore",
        "hausdorff",
        "area_error",
        "components",
        "largest_component",
        "faces",
        "seconds",
        "error",
    ];
    // Writing into memory cannot fail; the quoting of odd names is csv's.
    let _ = w.write_record(header);
    for x in &r.results {
        let m = x.metrics.as_ref();
        let f =
            |v: Option<f64>, digits: usize| v.map_or(String::new(), |v| format!("{v:.digits$}"));
        let _ = w.write_record([
            x.method.clone(),
            x.views.to_string(),
            x.object.clone(),
            f(m.map(|m| m.cd_l2), 6),
            f(m.map(|m| m.cd_l1), 6),
            f(m.map(|m| m.emd), 6),
            f(m.map(|m| m.surface_error), 6),
            f(m.map(|m| m.fscore), 4),
            f(m.map(|m| m.hausdorff), 5),
            f(m.map(|m| m.area_error), 3),
            m.map_or(String::new(), |m| m.components.to_string()),
            f(m.map(|m| m.largest_component), 4),
            x.faces.to_string(),
            format!("{:.3}", x.seconds),
            x.error.clone().unwrap_or_default(),
        ]);
    }
    String::from_utf8(w.into_inner().unwrap_or_default()).unwrap_or_default()
}

/// Writes table.md, results.csv, summary.json and report.md into `out`.
pub fn write_report(
    r: &EvalReport,
    spec: &EvalSpec,
    galleries: &[String],
    out: &Path,
) -> Result<(), EvalError> {
    let w = |name: &str, text: &str| {
        let p = out.join(name);
        proximity3d_geometry::io::atomic_write(&p, text.as_bytes()).map_err(|e| ferr(&p, e))
    };
    let table = table_markdown(r) + &sweep_markdown(r);
    w("table.md", &table)?;
    w("results.csv", &results_csv(r))?;
    w(
        "summary.json",
        &serde_json::to_string_pretty(&serde_json::json!({
            "split": r.split,
            "objects": r.objects.len(),
            "views": spec.views,
            "points": r.points,
            "emd_points": r.emd_points,
            "resolution": spec.resolution,
            "seed": spec.seed,
            "perturbed": spec.perturb.is_some(),
            "perturbation": spec.perturb,
            "calibrated": spec.calibration.is_some(),
            "rows": r.rows,
            "floor": r.floor,
            "by_source": r.by_source,
        }))
        .map_err(|e| ferr(out, e))?,
    )?;
    let mut md = format!(
        "# Evaluation: {} split of {}\n\n{} objects; V-subsets of each object's views drawn with seed {} \
         (the same for every method); metrics in TouchSDF's [-1, 1] normalisation of the ground truth \
         with {} points ({} for the exact EMD), decoder extraction at {}³ (docs/metrics.md).\n\n",
        r.split,
        spec.data.display(),
        r.objects.len(),
        spec.seed,
        r.points,
        r.emd_points,
        spec.resolution
    );
    if let Some(p) = &spec.perturb {
        md += &format!(
            "Every scan was perturbed as a real sensor's before any method saw it (`--perturbed`, \
             docs/metrics.md): gain ×(1 ± {}) per channel, N(0, {}²) per reading, {} % dead channels, \
             poses told {:.2}° and {} mm off.\n\n",
            p.gain,
            p.noise,
            100.0 * p.dead,
            p.rotation.to_degrees(),
            1000.0 * p.translation
        );
    }
    if spec.calibration.is_some() {
        md += "Every scan's fields were mapped into the prior's units before any method saw them: \
               g ≈ a·C + b per channel, fitted on another dataset's training views (`--calibrate-on`).\n\n";
    }
    md += &table;
    md += &format!(
        "\nThe sampling floor (each ground truth against an independent {}-point resampling of \
         itself) is what a perfect reconstruction would score. The paper's figures read sensibly \
         only in unit-cube units (docs/metrics.md), hence the unit-cube column.\n\n",
        r.points
    );
    md += "Files: [per-object results](results.csv), [summary](summary.json), [table](table.md)";
    for g in galleries {
        md += &format!(", [{g}]({g})");
    }
    md += ".\n";
    for g in galleries {
        md += &format!("\n![{g}]({g})\n");
    }
    w("report.md", &md)
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_sweep_has_one_row_per_method_and_a_column_per_view_count() {
        let row = |method: &str, views: usize, cd: f64, failures: usize| crate::harness::Row {
            method: method.into(),
            views,
            objects: 2,
            failures,
            cd_l2: cd,
            ..Default::default()
        };
        let rows = vec![
            row("hull", 8, 0.1, 0),
            row("hull", 16, 0.2, 0),
            row("msa", 8, 0.05, 2),
            row("msa", 16, 0.03, 0),
        ];
        let r = crate::harness::EvalReport {
            objects: vec!["proc_0".into(), "val__a__b".into()],
            by_source: vec![crate::harness::SourceRows {
                source: "procedural".into(),
                objects: 1,
                rows: rows.clone(),
                floor: row("floor", 0, 0.001, 0),
            }],
            rows,
            floor: row("floor", 0, 0.001, 0),
            ..Default::default()
        };
        let s = super::sweep_markdown(&r);
        assert!(s.contains("| method | V = 8 | V = 16 |"), "{s}");
        assert!(
            s.contains("| proximity hull (no learning) | 0.1000 | 0.2000 |"),
            "{s}"
        );
        // Every object failed at V = 8: no mean to show.
        assert!(s.contains("| MSA | – | 0.0300 |"), "{s}");
        assert!(s.contains("procedural (1 objects)"), "{s}");
    }

    #[test]
    fn the_csv_quotes_names_and_leaves_failed_metrics_empty() {
        let r = crate::harness::EvalReport {
            results: vec![crate::harness::ObjectResult {
                method: "hull".into(),
                views: 8,
                object: "a,b".into(),
                metrics: None,
                error: Some("no surface, \"empty\"".into()),
                faces: 0,
                seconds: 0.5,
            }],
            ..Default::default()
        };
        let text = super::results_csv(&r);
        let mut rd = csv::Reader::from_reader(text.as_bytes());
        let row = rd.records().next().unwrap().unwrap();
        assert_eq!(&row[2], "a,b");
        assert_eq!(&row[3], "");
        assert_eq!(
            (&row[10], &row[11]),
            ("", ""),
            "no components for a failed result"
        );
        assert_eq!(&row[14], "no surface, \"empty\"");
    }
}
