//! PNG pictures for proximity3d: a small z-buffered software rasteriser (shaded
//! meshes, depth-tested points and lines, bitmap text, colour bars) and the
//! figures built on it (sensing manifolds, proximity fields, scan sets).
//!
//! Hand-written rasteriser: the pictures need only flat-shaded triangles, dots
//! and lines into a depth buffer, which no small, CPU-only crate does with depth.

#![warn(missing_docs)]

pub mod figures;

use std::path::Path;

use glam::{DMat3, DVec3};
use proximity3d_geometry::TriMesh;

/// A linear RGB colour, each channel in [0, 1].
pub type Rgb = [f32; 3];

/// White.
pub const WHITE: Rgb = [1.0, 1.0, 1.0];
/// Black.
pub const BLACK: Rgb = [0.0, 0.0, 0.0];
/// The grey of ground-truth meshes.
pub const GREY: Rgb = [0.72, 0.72, 0.74];

/// A picture could not be written.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// Writing the file failed.
    #[error("{path}: {reason}")]
    Write {
        /// The picture's file.
        path: String,
        /// Why.
        reason: String,
    },
}

/// An RGB image with a depth buffer (view-space distance; smaller is nearer).
#[derive(Debug, Clone)]
pub struct Canvas {
    /// Pixels per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// The colour of each pixel, row by row.
    pub pixels: Vec<Rgb>,
    /// The depth of each pixel (view-space distance; infinity where nothing is drawn).
    pub depth: Vec<f32>,
}

/// A perspective camera looking from `eye` at `target`.
#[derive(Debug, Clone, Copy)]
pub struct Camera {
    /// Where the camera is.
    pub eye: DVec3,
    /// World → camera rotation (rows: right, up, back).
    pub rot: DMat3,
    /// Focal length in pixels.
    pub focal: f64,
    /// The image centre's column.
    pub cx: f64,
    /// The image centre's row.
    pub cy: f64,
}

impl Camera {
    /// A camera at `eye` looking at `target`, with `up` up and a vertical field of view of `fov_y_deg`, for a `width` × `height` image.
    pub fn look_at(
        eye: DVec3,
        target: DVec3,
        up: DVec3,
        fov_y_deg: f64,
        width: usize,
        height: usize,
    ) -> Camera {
        let back = (eye - target).normalize();
        let right = up.cross(back).try_normalize().unwrap_or(DVec3::X);
        let up2 = back.cross(right);
        Camera {
            eye,
            rot: DMat3::from_cols(right, up2, back).transpose(),
            focal: 0.5 * height as f64 / (0.5 * fov_y_deg.to_radians()).tan(),
            cx: 0.5 * width as f64,
            cy: 0.5 * height as f64,
        }
    }

    /// A camera along `dir` (from the target towards the eye) that frames a ball.
    pub fn framing(
        centre: DVec3,
        radius: f64,
        dir: DVec3,
        up: DVec3,
        width: usize,
        height: usize,
    ) -> Camera {
        let fov = 30.0f64;
        let dist = radius / (0.5 * fov.to_radians()).sin() * 1.05;
        Camera::look_at(
            centre + dir.normalize() * dist,
            centre,
            up,
            fov,
            width,
            height,
        )
    }

    /// Pixel x, y and depth; `None` behind the camera.
    pub fn project(&self, p: DVec3) -> Option<(f64, f64, f64)> {
        let q = self.rot * (p - self.eye);
        let z = -q.z;
        if z <= 1e-9 {
            return None;
        }
        Some((
            self.cx + self.focal * q.x / z,
            self.cy - self.focal * q.y / z,
            z,
        ))
    }

    /// Direction from the camera towards `p`.
    pub fn view_dir(&self, p: DVec3) -> DVec3 {
        (p - self.eye).normalize()
    }
}

impl Canvas {
    /// A canvas filled with `background`, depth at infinity.
    pub fn new(width: usize, height: usize, background: Rgb) -> Canvas {
        Canvas {
            width,
            height,
            pixels: vec![background; width * height],
            depth: vec![f32::INFINITY; width * height],
        }
    }

    #[inline]
    fn put(&mut self, x: i64, y: i64, z: f32, c: Rgb) {
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return;
        }
        let i = y as usize * self.width + x as usize;
        if z <= self.depth[i] {
            self.depth[i] = z;
            self.pixels[i] = c;
        }
    }

    /// Sets a pixel with no depth test (overlays: text, colour bars).
    pub fn set(&mut self, x: i64, y: i64, c: Rgb) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            let i = y as usize * self.width + x as usize;
            self.pixels[i] = c;
        }
    }

    /// Fills a rectangle (overlay).
    pub fn fill_rect(&mut self, x: i64, y: i64, w: i64, h: i64, c: Rgb) {
        for yy in y..y + h {
            for xx in x..x + w {
                self.set(xx, yy, c);
            }
        }
    }

    /// Draws triangles with flat Lambert shading (two-sided) and per-vertex colours.
    pub fn draw_mesh(&mut self, cam: &Camera, mesh: &TriMesh, colour: &dyn Fn(usize) -> Rgb) {
        let proj: Vec<Option<(f64, f64, f64)>> =
            mesh.vertices.iter().map(|v| cam.project(*v)).collect();
        let light = cam.rot.transpose() * DVec3::new(-0.35, 0.55, 0.75).normalize();
        for (fi, f) in mesh.faces.iter().enumerate() {
            let (Some(a), Some(b), Some(c)) = (
                proj[f[0] as usize],
                proj[f[1] as usize],
                proj[f[2] as usize],
            ) else {
                continue;
            };
            let n = mesh.face_area_normal(fi).normalize_or_zero();
            let shade = (0.35 + 0.65 * n.dot(light).abs()) as f32;
            let cols = [
                colour(f[0] as usize),
                colour(f[1] as usize),
                colour(f[2] as usize),
            ];
            self.raster(a, b, c, |w| {
                let mut o = [0.0f32; 3];
                for k in 0..3 {
                    o[k] = (cols[0][k] * w[0] + cols[1][k] * w[1] + cols[2][k] * w[2]) * shade;
                }
                o
            });
        }
    }

    fn raster(
        &mut self,
        a: (f64, f64, f64),
        b: (f64, f64, f64),
        c: (f64, f64, f64),
        shade: impl Fn([f32; 3]) -> Rgb,
    ) {
        let area = (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0);
        if area.abs() < 1e-12 {
            return;
        }
        let x0 = a.0.min(b.0).min(c.0).floor().max(0.0) as i64;
        let x1 = a.0.max(b.0).max(c.0).ceil().min(self.width as f64 - 1.0) as i64;
        let y0 = a.1.min(b.1).min(c.1).floor().max(0.0) as i64;
        let y1 = a.1.max(b.1).max(c.1).ceil().min(self.height as f64 - 1.0) as i64;
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                let w0 = ((b.0 - px) * (c.1 - py) - (b.1 - py) * (c.0 - px)) / area;
                let w1 = ((c.0 - px) * (a.1 - py) - (c.1 - py) * (a.0 - px)) / area;
                let w2 = 1.0 - w0 - w1;
                if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                    continue;
                }
                let z = (w0 * a.2 + w1 * b.2 + w2 * c.2) as f32;
                self.put(x, y, z, shade([w0 as f32, w1 as f32, w2 as f32]));
            }
        }
    }

    /// A depth-tested dot of `radius` pixels with an optional outline.
    pub fn draw_dot(&mut self, cam: &Camera, p: DVec3, radius: f64, c: Rgb, outline: Option<Rgb>) {
        let Some((x, y, z)) = cam.project(p) else {
            return;
        };
        let r = radius.max(0.5);
        let z = z as f32 * 0.997; // in front of the surface it lies on and of lines
        for yy in (y - r - 1.0).floor() as i64..=(y + r + 1.0).ceil() as i64 {
            for xx in (x - r - 1.0).floor() as i64..=(x + r + 1.0).ceil() as i64 {
                let d = ((xx as f64 + 0.5 - x).powi(2) + (yy as f64 + 0.5 - y).powi(2)).sqrt();
                if d <= r {
                    let col = match outline {
                        Some(o) if d > r - 1.2 => o,
                        _ => c,
                    };
                    self.put(xx, yy, z, col);
                }
            }
        }
    }

    /// A depth-tested line of `width` pixels.
    pub fn draw_line(&mut self, cam: &Camera, a: DVec3, b: DVec3, c: Rgb, width: f64) {
        let (Some(pa), Some(pb)) = (cam.project(a), cam.project(b)) else {
            return;
        };
        let len = ((pb.0 - pa.0).powi(2) + (pb.1 - pa.1).powi(2)).sqrt();
        let n = (len.ceil() as usize).max(1) * 2;
        let r = (0.5 * width).max(0.5);
        for i in 0..=n {
            let t = i as f64 / n as f64;
            let (x, y, z) = (
                pa.0 + (pb.0 - pa.0) * t,
                pa.1 + (pb.1 - pa.1) * t,
                (pa.2 + (pb.2 - pa.2) * t) as f32 * 0.998,
            );
            for yy in (y - r).floor() as i64..=(y + r).floor() as i64 {
                for xx in (x - r).floor() as i64..=(x + r).floor() as i64 {
                    self.put(xx, yy, z, c);
                }
            }
        }
    }

    /// Bitmap text (8 × 8 glyphs, scaled), no depth test. Returns the width drawn.
    pub fn text(&mut self, x: i64, y: i64, s: &str, c: Rgb, scale: i64) -> i64 {
        let mut cx = x;
        for ch in s.chars() {
            let code = ch as usize;
            let glyph = if code < 128 {
                font8x8::legacy::BASIC_LEGACY[code]
            } else {
                font8x8::legacy::BASIC_LEGACY[b'?' as usize]
            };
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..8 {
                    if bits & (1 << col) != 0 {
                        self.fill_rect(cx + col * scale, y + row as i64 * scale, scale, scale, c);
                    }
                }
            }
            cx += 8 * scale;
        }
        cx - x
    }

    /// A vertical colour bar from `lo` (bottom) to `hi` (top) with labels.
    /// `rect` is (x, y, width, height) in pixels; `range` is (lo, hi).
    pub fn colour_bar(&mut self, rect: [i64; 4], range: (f64, f64), label: &str) {
        let [x, y, w, h] = rect;
        let (lo, hi) = range;
        for yy in 0..h {
            let t = 1.0 - yy as f64 / (h - 1).max(1) as f64;
            self.fill_rect(x, y + yy, w, 1, colour_map(t));
        }
        for (t, v) in [(0.0, lo), (0.5, 0.5 * (lo + hi)), (1.0, hi)] {
            let yy = y + ((1.0 - t) * (h - 1) as f64) as i64;
            self.fill_rect(x + w, yy, 3, 1, BLACK);
            self.text(x + w + 8, yy - 4, &format!("{v:.2}"), BLACK, 1);
        }
        self.text(x - 2, y - 14, label, BLACK, 1);
    }

    /// Copies `other` onto this canvas at (x, y).
    pub fn blit(&mut self, other: &Canvas, x: usize, y: usize) {
        for yy in 0..other.height {
            for xx in 0..other.width {
                self.set(
                    (x + xx) as i64,
                    (y + yy) as i64,
                    other.pixels[yy * other.width + xx],
                );
            }
        }
    }

    /// The pixels as 8-bit RGB, row by row.
    pub fn to_rgb8(&self) -> Vec<u8> {
        self.pixels
            .iter()
            .flat_map(|p| p.map(|c| (c.clamp(0.0, 1.0) * 255.0 + 0.5) as u8))
            .collect()
    }

    /// Encodes as PNG and writes it atomically.
    pub fn save_png(&self, path: &Path) -> Result<(), RenderError> {
        let err = |reason: String| RenderError::Write {
            path: path.display().to_string(),
            reason,
        };
        let mut buf = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut buf, self.width as u32, self.height as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header().map_err(|e| err(e.to_string()))?;
            w.write_image_data(&self.to_rgb8())
                .map_err(|e| err(e.to_string()))?;
        }
        proximity3d_geometry::io::atomic_write(path, &buf).map_err(|e| err(e.to_string()))
    }
}

/// The colour map for responses and other scalars (viridis), t in [0, 1].
pub fn colour_map(t: f64) -> Rgb {
    let c = colorous::VIRIDIS.eval_continuous(t.clamp(0.0, 1.0));
    [c.r as f32 / 255.0, c.g as f32 / 255.0, c.b as f32 / 255.0]
}

/// Distinct colours for categories (views, panels).
pub fn category_colour(i: usize) -> Rgb {
    let c = colorous::TABLEAU10[i % 10];
    [c.r as f32 / 255.0, c.g as f32 / 255.0, c.b as f32 / 255.0]
}
