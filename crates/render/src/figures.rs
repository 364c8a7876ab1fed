//! The figures: a sensing manifold, a proximity field on it, a scan set, meshes.

use glam::DVec3;
use proximity3d_geometry::TriMesh;
use proximity3d_sensor::{Pose, SensingManifold};

use crate::{category_colour, colour_map, Camera, Canvas, Rgb, BLACK, GREY, WHITE};

/// The direction the figures look from (object or sensor frame): oblique, from
/// above the sensing side.
const VIEW_DIR: DVec3 = DVec3::new(0.9, -1.3, 1.1);

/// The centre of `points`' bounding box and the radius of the ball about it that
/// holds them all.
pub fn bounds_ball(points: impl Iterator<Item = DVec3>) -> (DVec3, f64) {
    let pts: Vec<DVec3> = points.collect();
    let b = proximity3d_geometry::Aabb::from_points(&pts);
    let c = b.center();
    (c, pts.iter().map(|p| p.distance(c)).fold(1e-6, f64::max))
}

fn sensor_points(s: &SensingManifold) -> Vec<DVec3> {
    s.sites
        .iter()
        .copied()
        .chain(s.surface.iter().flat_map(|m| m.vertices.iter().copied()))
        .collect()
}

/// The sensor: its surface, the graph, the sites and their frames (t¹ red,
/// t² green, n blue).
pub fn sensor(s: &SensingManifold, width: usize, height: usize) -> Canvas {
    let mut cv = Canvas::new(width, height, WHITE);
    let (c, r) = bounds_ball(sensor_points(s).into_iter());
    let cam = Camera::framing(c, r, VIEW_DIR, DVec3::Z, width, height);
    if let Some(m) = &s.surface {
        cv.draw_mesh(&cam, m, &|_| GREY);
    }
    let spacing = mean_edge(s);
    for &[a, b] in &s.edges {
        cv.draw_line(
            &cam,
            s.sites[a as usize],
            s.sites[b as usize],
            [0.25, 0.25, 0.3],
            1.0,
        );
    }
    for (j, x) in s.sites.iter().enumerate() {
        let f = s.frames[j];
        let l = 0.45 * spacing;
        cv.draw_line(&cam, *x, *x + f.x_axis * l, [0.85, 0.15, 0.1], 1.5);
        cv.draw_line(&cam, *x, *x + f.y_axis * l, [0.1, 0.65, 0.15], 1.5);
        cv.draw_line(&cam, *x, *x + f.z_axis * l, [0.1, 0.3, 0.9], 1.5);
        cv.draw_dot(&cam, *x, 3.0, [0.95, 0.75, 0.1], Some(BLACK));
    }
    let title = format!("{}: {} sites, {} edges", s.name, s.len(), s.edges.len());
    cv.text(10, 10, &title, BLACK, 2);
    cv.text(10, height as i64 - 20, "t1 red, t2 green, n blue", BLACK, 1);
    cv
}

/// The sensor's electrodes: the weft strips (orange) and the warp strips beneath
/// them (blue), with the sites where they cross.
pub fn sensor_electrodes(
    s: &SensingManifold,
    wefts: &[TriMesh],
    warps: &[TriMesh],
    width: usize,
    height: usize,
) -> Canvas {
    let mut cv = Canvas::new(width, height, WHITE);
    let (c, r) = bounds_ball(sensor_points(s).into_iter());
    let cam = Camera::framing(c, r, VIEW_DIR, DVec3::Z, width, height);
    for m in warps {
        cv.draw_mesh(&cam, m, &|_| [0.15, 0.35, 0.85]);
    }
    for m in wefts {
        cv.draw_mesh(&cam, m, &|_| [0.95, 0.55, 0.1]);
    }
    for x in &s.sites {
        cv.draw_dot(&cam, *x, 2.5, BLACK, None);
    }
    let title = format!("{}: {} wefts, {} warps", s.name, wefts.len(), warps.len());
    cv.text(10, 10, &title, BLACK, 2);
    cv.text(
        10,
        height as i64 - 20,
        "wefts orange (driven), warps blue (sensing, beneath), sites black",
        BLACK,
        1,
    );
    cv
}

fn mean_edge(s: &SensingManifold) -> f64 {
    if s.edges.is_empty() {
        return 0.01;
    }
    s.edges
        .iter()
        .map(|&[a, b]| s.sites[a as usize].distance(s.sites[b as usize]))
        .sum::<f64>()
        / s.edges.len() as f64
}

/// Interpolated site values on the surface's vertices (Gaussian weights over the
/// site spacing); vertices far from every site (the back, the base) are `None`.
fn surface_values(s: &SensingManifold, values: &[f32]) -> Vec<Option<f64>> {
    let Some(m) = &s.surface else {
        return Vec::new();
    };
    let h = mean_edge(s);
    m.vertices
        .iter()
        .map(|v| {
            let (mut num, mut den, mut near) = (0.0, 0.0, f64::INFINITY);
            for (j, x) in s.sites.iter().enumerate() {
                let d2 = v.distance_squared(*x);
                near = near.min(d2);
                let w = (-d2 / (0.5 * h * h)).exp();
                num += w * values[j] as f64;
                den += w;
            }
            (near.sqrt() < 0.8 * h && den > 0.0).then(|| num / den)
        })
        .collect()
}

/// One proximity field on the sensor: the surface coloured by response, the sites
/// as dots, a colour bar from 0 to `vmax`.
pub fn field(
    s: &SensingManifold,
    values: &[f32],
    vmax: f64,
    title: &str,
    width: usize,
    height: usize,
) -> Canvas {
    field_labelled(s, values, vmax, title, "g", width, height)
}

/// [`field`] with the colour bar labelled `label` (`C` for physics fields).
pub fn field_labelled(
    s: &SensingManifold,
    values: &[f32],
    vmax: f64,
    title: &str,
    label: &str,
    width: usize,
    height: usize,
) -> Canvas {
    let mut cv = Canvas::new(width, height, WHITE);
    let bar = 70usize;
    let (c, r) = bounds_ball(sensor_points(s).into_iter());
    // Look at the strongest site, so that what the sensor felt faces the camera.
    let jmax = (0..values.len())
        .max_by(|&a, &b| values[a].total_cmp(&values[b]))
        .unwrap_or(0);
    let dir = if values.get(jmax).copied().unwrap_or(0.0) > 0.0 {
        (s.normal(jmax) + 0.6 * VIEW_DIR.normalize()).normalize()
    } else {
        VIEW_DIR
    };
    let up = if dir.cross(DVec3::Z).length() > 0.2 {
        DVec3::Z
    } else {
        DVec3::Y
    };
    let cam = Camera::framing(c, r, dir, up, width - bar, height);
    let vmax = vmax.max(1e-6);
    let sv = surface_values(s, values);
    if let Some(m) = &s.surface {
        cv.draw_mesh(&cam, m, &|i| {
            sv.get(i)
                .copied()
                .flatten()
                .map_or(GREY, |v| colour_map(v / vmax))
        });
    }
    for (j, x) in s.sites.iter().enumerate() {
        cv.draw_dot(
            &cam,
            *x,
            3.5,
            colour_map(values[j] as f64 / vmax),
            Some(BLACK),
        );
    }
    cv.text(10, 10, title, BLACK, 1);
    cv.colour_bar(
        [(width - bar + 12) as i64, 40, 14, height as i64 - 80],
        (0.0, vmax),
        label,
    );
    cv
}

/// The object and the sensor poses around it: each pose's sites coloured by its
/// response, and a line along its sensing axis.
pub fn scan_set(
    object: &TriMesh,
    s: &SensingManifold,
    poses: &[Pose],
    fields: &[Vec<f32>],
    width: usize,
    height: usize,
) -> Canvas {
    let mut cv = Canvas::new(width, height, WHITE);
    let mut pts: Vec<DVec3> = object.vertices.clone();
    for p in poses {
        pts.extend(s.sites.iter().map(|x| p.apply(*x)));
    }
    let (c, r) = bounds_ball(pts.into_iter());
    let cam = Camera::framing(c, r, VIEW_DIR, DVec3::Z, width, height);
    cv.draw_mesh(&cam, object, &|_| [0.85, 0.55, 0.35]);
    let vmax = fields.iter().flatten().fold(1e-6f32, |a, &b| a.max(b)) as f64;
    for (i, (p, f)) in poses.iter().zip(fields).enumerate() {
        let col: Rgb = category_colour(i);
        let axis_from = p.apply(DVec3::ZERO);
        cv.draw_line(
            &cam,
            axis_from,
            p.apply(DVec3::new(0.0, 0.0, 0.02)),
            col,
            1.0,
        );
        for (j, x) in s.sites.iter().enumerate() {
            let g = f[j] as f64;
            if g > 0.0 {
                cv.draw_dot(&cam, p.apply(*x), 2.0, colour_map(g / vmax), None);
            }
        }
    }
    cv.text(
        10,
        10,
        &format!(
            "{} views of the {} sensor (axes; active sites by response)",
            poses.len(),
            s.name
        ),
        BLACK,
        1,
    );
    cv
}

/// A shaded mesh on its own.
pub fn mesh(m: &TriMesh, colour: Rgb, title: &str, width: usize, height: usize) -> Canvas {
    let mut cv = Canvas::new(width, height, WHITE);
    let (c, r) = bounds_ball(m.vertices.iter().copied());
    let cam = Camera::framing(c, r, VIEW_DIR, DVec3::Z, width, height);
    cv.draw_mesh(&cam, m, &|_| colour);
    cv.text(10, 10, title, BLACK, 1);
    cv
}

/// Meshes drawn together, each in its colour, seen from `dir` (towards the eye;
/// `None`: the usual view) and framed on the ball `frame` (centre, radius) or,
/// without one, on all of them; `title` at the top left; `size` pixels square.
pub fn scene(
    parts: &[(&TriMesh, Rgb)],
    dir: Option<DVec3>,
    frame: Option<(DVec3, f64)>,
    title: &str,
    size: usize,
) -> Canvas {
    let mut cv = Canvas::new(size, size, WHITE);
    let (c, r) = frame
        .unwrap_or_else(|| bounds_ball(parts.iter().flat_map(|(m, _)| m.vertices.iter().copied())));
    let dir = dir.and_then(|d| d.try_normalize()).unwrap_or(VIEW_DIR);
    let up = if dir.cross(DVec3::Z).length() > 0.1 {
        DVec3::Z
    } else {
        DVec3::Y
    };
    let cam = Camera::framing(c, r, dir, up, size, size);
    for (m, colour) in parts {
        cv.draw_mesh(&cam, m, &|_| *colour);
    }
    cv.text(10, 10, title, BLACK, 1);
    cv
}

/// Rows of captioned meshes, each row drawn from one camera framed on its
/// first mesh, so that results sit at the scale of the object they stand
/// beside; the first column grey (the ground truth), the rest `colour`; panels
/// `size` pixels square, short rows padded.
pub fn mesh_rows(rows: &[Vec<(&TriMesh, String)>], size: usize, colour: Rgb) -> Canvas {
    let cols = rows.iter().map(Vec::len).max().unwrap_or(1).max(1);
    let mut panels = Vec::new();
    for row in rows {
        let Some((first, _)) = row.first() else {
            continue;
        };
        let (c, r) = bounds_ball(first.vertices.iter().copied());
        let cam = Camera::framing(c, r, VIEW_DIR, DVec3::Z, size, size);
        for (i, (m, caption)) in row.iter().enumerate() {
            let mut cv = Canvas::new(size, size, WHITE);
            let col = if i == 0 { [0.7, 0.7, 0.72] } else { colour };
            cv.draw_mesh(&cam, m, &|_| col);
            cv.text(10, 10, caption, BLACK, 1);
            panels.push(cv);
        }
        for _ in row.len()..cols {
            panels.push(Canvas::new(size, size, WHITE));
        }
    }
    grid(&panels, cols)
}

/// Panels side by side in rows of `cols`.
pub fn grid(panels: &[Canvas], cols: usize) -> Canvas {
    let cols = cols.max(1);
    let w = panels.iter().map(|p| p.width).max().unwrap_or(1);
    let h = panels.iter().map(|p| p.height).max().unwrap_or(1);
    let rows = panels.len().div_ceil(cols);
    let mut out = Canvas::new(w * cols, h * rows.max(1), WHITE);
    for (i, p) in panels.iter().enumerate() {
        out.blit(p, (i % cols) * w, (i / cols) * h);
    }
    out
}

/// Loss curves on a log scale: each series is (label, points (x, y)); y ≤ 0 is skipped.
pub fn loss_curve(
    series: &[(&str, Vec<(f64, f64)>)],
    title: &str,
    width: usize,
    height: usize,
) -> Canvas {
    let mut cv = Canvas::new(width, height, WHITE);
    let (l, r, t, b) = (70i64, 20i64, 40i64, 40i64);
    let pts = || {
        series
            .iter()
            .flat_map(|(_, v)| v.iter())
            .filter(|p| p.1 > 0.0 && p.1.is_finite())
    };
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for p in pts() {
        x0 = x0.min(p.0);
        x1 = x1.max(p.0);
        y0 = y0.min(p.1.log10());
        y1 = y1.max(p.1.log10());
    }
    cv.text(l, 12, title, BLACK, 1);
    if !x0.is_finite() {
        return cv;
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let (y0, y1) = (y0.floor(), y1.ceil().max(y0.floor() + 1.0));
    let (pw, ph) = (width as i64 - l - r, height as i64 - t - b);
    let px = |x: f64| l + ((x - x0) / (x1 - x0) * pw as f64) as i64;
    let py = |y: f64| t + ph - ((y.log10() - y0) / (y1 - y0) * ph as f64) as i64;
    cv.fill_rect(l, t + ph, pw, 1, BLACK);
    cv.fill_rect(l, t, 1, ph, BLACK);
    let mut e = y0;
    while e <= y1 + 1e-9 {
        let y = t + ph - ((e - y0) / (y1 - y0) * ph as f64) as i64;
        cv.fill_rect(l - 4, y, 4, 1, BLACK);
        cv.fill_rect(l + 1, y, pw - 1, 1, [0.9, 0.9, 0.9]);
        cv.text(6, y - 4, &format!("1e{}", e as i64), BLACK, 1);
        e += 1.0;
    }
    for k in 0..=4 {
        let x = x0 + (x1 - x0) * k as f64 / 4.0;
        cv.fill_rect(px(x), t + ph, 1, 4, BLACK);
        // Centred under the tick, kept inside the picture (8 px a character).
        let label = format!("{}", x.round() as i64);
        let w = 8 * label.len() as i64;
        let at = (px(x) - w / 2).clamp(0, width as i64 - w - 2);
        cv.text(at, t + ph + 8, &label, BLACK, 1);
    }
    for (i, (name, v)) in series.iter().enumerate() {
        let c = category_colour(i);
        let mut last: Option<(i64, i64)> = None;
        for p in v.iter().filter(|p| p.1 > 0.0 && p.1.is_finite()) {
            let q = (px(p.0), py(p.1));
            if let Some(a) = last {
                let n = (a.0 - q.0).abs().max((a.1 - q.1).abs()).max(1);
                for s in 0..=n {
                    let x = a.0 + (q.0 - a.0) * s / n;
                    let y = a.1 + (q.1 - a.1) * s / n;
                    cv.fill_rect(x, y, 2, 2, c);
                }
            }
            last = Some(q);
        }
        cv.fill_rect(width as i64 - 160, t + 10 + 14 * i as i64, 12, 3, c);
        cv.text(width as i64 - 144, t + 6 + 14 * i as i64, name, BLACK, 1);
    }
    cv
}

/// A scatter of (x, y) series on equal linear axes from 0 to the largest value,
/// with the line y = x: a prediction against its truth.
pub fn scatter(
    series: &[(&str, Vec<(f64, f64)>)],
    x_label: &str,
    y_label: &str,
    title: &str,
    width: usize,
    height: usize,
) -> Canvas {
    let mut cv = Canvas::new(width, height, WHITE);
    let (l, r, t, b) = (70i64, 20i64, 40i64, 50i64);
    cv.text(l, 12, title, BLACK, 1);
    let top = series
        .iter()
        .flat_map(|(_, v)| v.iter())
        .flat_map(|p| [p.0, p.1])
        .filter(|x| x.is_finite())
        .fold(0.0f64, f64::max);
    let top = if top > 0.0 { top * 1.05 } else { 1.0 };
    let (pw, ph) = (width as i64 - l - r, height as i64 - t - b);
    let px = |x: f64| l + (x / top * pw as f64) as i64;
    let py = |y: f64| t + ph - (y / top * ph as f64) as i64;
    cv.fill_rect(l, t + ph, pw, 1, BLACK);
    cv.fill_rect(l, t, 1, ph, BLACK);
    for k in 0..=4 {
        let v = top * k as f64 / 4.0;
        let label = format!("{v:.3}");
        cv.fill_rect(px(v), t + ph, 1, 4, BLACK);
        let w = 8 * label.len() as i64;
        cv.text(
            (px(v) - w / 2).clamp(0, width as i64 - w - 2),
            t + ph + 8,
            &label,
            BLACK,
            1,
        );
        cv.fill_rect(l - 4, py(v), 4, 1, BLACK);
        cv.text(4, py(v) - 4, &label, BLACK, 1);
    }
    let n = pw.min(ph).max(1);
    for s in 0..=n {
        let v = top * s as f64 / n as f64;
        cv.fill_rect(px(v), py(v), 1, 1, [0.75, 0.75, 0.75]);
    }
    for (i, (name, v)) in series.iter().enumerate() {
        let c = category_colour(i);
        for p in v.iter().filter(|p| p.0.is_finite() && p.1.is_finite()) {
            cv.fill_rect(px(p.0) - 2, py(p.1) - 2, 4, 4, c);
        }
        cv.fill_rect(l + 12, t + 20 + 14 * i as i64, 8, 8, c);
        cv.text(l + 26, t + 20 + 14 * i as i64, name, BLACK, 1);
    }
    cv.text(
        l + pw / 2 - 4 * x_label.len() as i64,
        t + ph + 28,
        x_label,
        BLACK,
        1,
    );
    cv.text(l + 6, t + 2, y_label, BLACK, 1);
    cv
}

/// One column of a comparison gallery: the ground truth above a result, each
/// with a caption.
pub struct GalleryPair<'a> {
    /// The ground truth, drawn above.
    pub truth: &'a TriMesh,
    /// The result, drawn below.
    pub result: &'a TriMesh,
    /// The caption under the ground truth.
    pub truth_caption: String,
    /// The caption under the result.
    pub result_caption: String,
}

/// Rows of up to `cols` pairs, each truth (grey) drawn above its result
/// (`colour`), panels `size` pixels square.
pub fn gallery(pairs: &[GalleryPair], cols: usize, size: usize, colour: Rgb) -> Canvas {
    let cols = cols.clamp(1, pairs.len().max(1));
    let mut panels = Vec::new();
    for chunk in pairs.chunks(cols) {
        for p in chunk {
            panels.push(mesh(
                p.truth,
                [0.7, 0.7, 0.72],
                &p.truth_caption,
                size,
                size,
            ));
        }
        for _ in chunk.len()..cols {
            panels.push(Canvas::new(size, size, WHITE));
        }
        for p in chunk {
            panels.push(mesh(p.result, colour, &p.result_caption, size, size));
        }
        for _ in chunk.len()..cols {
            panels.push(Canvas::new(size, size, WHITE));
        }
    }
    grid(&panels, cols)
}

#[cfg(test)]
mod tests {
    use proximity3d_geometry::procedural::{generate, Family, ProceduralOptions};
    use proximity3d_sensor::Preset;

    use super::*;
    use crate::WHITE;

    fn sphere() -> TriMesh {
        let o = ProceduralOptions {
            resolution: 24,
            size: 0.1,
            rotate: false,
        };
        generate(Family::Sphere, 1, &o)
    }

    /// The share of pixels that are not the white background.
    fn drawn(c: &Canvas) -> f64 {
        c.pixels.iter().filter(|p| **p != WHITE).count() as f64 / c.pixels.len() as f64
    }

    #[test]
    fn scatter_puts_points_on_equal_axes() {
        // (0, 0) at the axes' corner and (1, 1) at the top right, on y = x.
        let pts = vec![(0.0, 0.0), (1.0, 1.0)];
        let c = scatter(&[("a", pts)], "x", "y", "t", 300, 300);
        let colour = category_colour(0);
        let at = |x: usize, y: usize| c.pixels[y * c.width + x];
        // Axes from (70, 250) over 210 × 210 px to 1.05 × the largest value.
        let (l, b, w) = (70.0, 250.0, 210.0 / 1.05);
        assert_eq!(at(l as usize + 1, b as usize - 1), colour);
        assert_eq!(at((l + w) as usize, (b - w) as usize), colour);
        // Nothing off the diagonal's points is drawn in that colour.
        assert_ne!(at((l + w) as usize, b as usize - 3), colour);
    }

    #[test]
    fn mesh_rows_frame_each_row_on_its_first_mesh() {
        let m = sphere();
        let mut half = m.clone();
        for v in &mut half.vertices {
            *v *= 0.5;
        }
        let rows = vec![
            vec![(&m, "truth".to_string()), (&half, "half".to_string())],
            vec![(&half, "alone".to_string())],
        ];
        let c = mesh_rows(&rows, 100, [0.3, 0.5, 0.8]);
        assert_eq!((c.width, c.height), (200, 200));
        let share = |x0: usize, y0: usize| {
            let mut n = 0;
            for y in y0..y0 + 100 {
                for x in x0..x0 + 100 {
                    n += usize::from(c.pixels[y * c.width + x] != WHITE);
                }
            }
            n as f64 / 1e4
        };
        // The half-size sphere beside its truth covers about a quarter as much;
        // alone in its row it is framed as large as the truth.
        let (truth, beside, alone) = (share(0, 0), share(100, 0), share(0, 100));
        assert!(beside < 0.45 * truth, "{beside} vs {truth}");
        assert!((alone - truth).abs() < 0.1 * truth, "{alone} vs {truth}");
        // The padded panel is empty.
        assert_eq!(share(100, 100), 0.0);
    }

    #[test]
    fn figures_have_the_asked_size_and_draw_something() {
        let m = sphere();
        let c = mesh(&m, [0.8, 0.5, 0.3], "sphere", 160, 120);
        assert_eq!((c.width, c.height, c.pixels.len()), (160, 120, 160 * 120));
        // A sphere fills a good part of its picture, not all of it.
        let d = drawn(&c);
        assert!((0.1..0.9).contains(&d), "{d}");
        for p in [Preset::Hemisphere, Preset::Palm, Preset::Elbow] {
            let c = sensor(&p.build(), 200, 150);
            assert!(drawn(&c) > 0.05, "{}", p.name());
        }
        let pairs: Vec<GalleryPair> = (0..3)
            .map(|i| GalleryPair {
                truth: &m,
                result: &m,
                truth_caption: format!("truth {i}"),
                result_caption: format!("result {i}"),
            })
            .collect();
        let g = gallery(&pairs, 2, 100, [0.3, 0.5, 0.8]);
        assert!(
            g.width >= 200 && g.height >= 200,
            "{} × {}",
            g.width,
            g.height
        );
        let curve = loss_curve(
            &[
                ("train", vec![(0.0, 1.0), (1.0, 0.5)]),
                ("val", vec![(1.0, 0.6)]),
            ],
            "loss",
            300,
            200,
        );
        assert!(drawn(&curve) > 0.01);
    }

    #[test]
    fn pngs_are_written_whole_with_their_size() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("m.png");
        mesh(&sphere(), [0.8, 0.5, 0.3], "sphere", 64, 48)
            .save_png(&p)
            .unwrap();
        let b = std::fs::read(&p).unwrap();
        assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n");
        assert_eq!(u32::from_be_bytes(b[16..20].try_into().unwrap()), 64);
        assert_eq!(u32::from_be_bytes(b[20..24].try_into().unwrap()), 48);
        // A folder that does not exist is an error naming the file.
        let e = mesh(&sphere(), [0.8, 0.5, 0.3], "", 64, 48)
            .save_png(&d.path().join("no/such/m.png"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("m.png"), "{e}");
    }
}
