//! Closing the jaws: each finger moves in from the open width along the grasp axis
//! until its inner face first touches the surface.

use glam::DVec3;

use crate::gripper::{GraspFrame, Gripper};
use crate::object::GraspObject;
use crate::quality::Contact;

/// Rays across a finger's inner face: this many across the pad's width ...
const ACROSS: usize = 5;
/// ... and this many along the finger, tip to palm.
const ALONG: usize = 9;

/// Where one finger stopped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FingerContact {
    /// The contact: the surface point and its inward normal.
    pub contact: Contact,
    /// Its position on the finger's face, grasp frame (y across, z along).
    pub on_face: [f64; 2],
    /// Whether it falls on the pad (the last `pad_length` before the tip).
    pub on_pad: bool,
    /// cos of the angle between the finger's push and the inward normal: in the
    /// friction cone when at least [`Gripper::cone_cos`].
    pub alignment: f64,
    /// Where the finger's inner face stopped: its grasp-frame x (+ for finger 1,
    /// − for finger 2).
    pub stop: f64,
}

/// The closed jaws.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Closure {
    /// Finger 1 (on the axis's + side), then finger 2.
    pub fingers: [FingerContact; 2],
    /// The jaw opening at contact (m).
    pub width: f64,
}

/// Closes the jaws at `frame` on `object`: per finger, rays from the open position
/// across its inner face. The first hit of any is where the finger stops; the hits
/// within the pad's compliance of it form the contact patch, whose mean point and
/// mean inward normal are the contact (a flat face parallel to the pad gives the
/// pad's centre, a tilted one the strip along the pad's leading edge). `None` when
/// a finger meets nothing within the opening (the object is not between the jaws).
pub fn close(object: &GraspObject, frame: &GraspFrame, g: &Gripper) -> Option<Closure> {
    let half = g.max_opening / 2.0;
    let tip = g.tip_z();
    let finger = |side: f64| -> Option<(f64, FingerContact)> {
        let dir = -side * frame.axis;
        let mut hits: Vec<(f64, DVec3, DVec3, [f64; 2])> = Vec::with_capacity(ACROSS * ALONG);
        for i in 0..ACROSS {
            let y = g.pad_width * ((i as f64 + 0.5) / ACROSS as f64 - 0.5);
            for k in 0..ALONG {
                let z = tip - g.finger_depth * (k as f64 / (ALONG - 1) as f64);
                let origin = frame.to_object(DVec3::new(side * half, y, z));
                if let Some((t, p, n)) = object.ray(origin, dir, g.max_opening) {
                    hits.push((t, p, -n, [y, z]));
                }
            }
        }
        let first = hits.iter().map(|h| h.0).fold(f64::INFINITY, f64::min);
        if !first.is_finite() {
            return None;
        }
        let patch: Vec<_> = hits
            .iter()
            .filter(|h| h.0 <= first + g.pad_compliance)
            .collect();
        let m = patch.len() as f64;
        let point = patch.iter().map(|h| h.1).sum::<DVec3>() / m;
        let normal = patch.iter().map(|h| h.2).sum::<DVec3>().try_normalize()?;
        let on_face = [
            patch.iter().map(|h| h.3[0]).sum::<f64>() / m,
            patch.iter().map(|h| h.3[1]).sum::<f64>() / m,
        ];
        Some((
            first,
            FingerContact {
                contact: Contact { point, normal },
                on_face,
                on_pad: on_face[1] >= tip - g.pad_length - 1e-12,
                alignment: dir.dot(normal),
                stop: side * (half - first),
            },
        ))
    };
    let (t1, f1) = finger(1.0)?;
    let (t2, f2) = finger(-1.0)?;
    Some(Closure {
        fingers: [f1, f2],
        width: (g.max_opening - t1 - t2).max(0.0),
    })
}
