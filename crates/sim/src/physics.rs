//! Fields from electrostatics (crates/physics, docs/physics.md) at given poses: each
//! site's mutual capacitance C̃_j with the object, its no-object baseline C0_j, and
//! the normalised field C_j = |C̃_j − C0_j| / C0_j (clamped to 1).
//!
//! The poses come from elsewhere, usually the valid-view scanner on the geometric
//! prior: physics decides what the sensor reads, not where it may go.

use proximity3d_geometry::TriMesh;
use proximity3d_physics::conductor::Conductor;
use proximity3d_physics::electrodes::{layout, ElectrodeSettings};
use proximity3d_physics::panelize::to_budget;
use proximity3d_physics::response::ObjectCase;
use proximity3d_physics::view::{ObjectSystem, SensorSystem};
use proximity3d_physics::PhysicsError;
use proximity3d_sensor::{Pose, SensingManifold};
use serde::{Deserialize, Serialize};

use crate::scan_set::RawCapacitance;

/// The solver's name and version, recorded with every physics field.
pub const SOLVER: &str = "proximity3d-physics collocation-bem 1";

/// The physics settings (`--physics FILE.toml`), recorded in scans and datasets.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhysicsConfig {
    /// The electrodes' geometry and mesh.
    pub electrodes: ElectrodeSettings,
    /// Panels the object is decimated to.
    pub object_panels: usize,
    /// Grounded or floating.
    pub object: ObjectCase,
    /// Relative permittivity of the medium.
    pub eps_r: f64,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        PhysicsConfig {
            electrodes: ElectrodeSettings::default(),
            object_panels: 2000,
            object: ObjectCase::Grounded,
            eps_r: 1.0,
        }
    }
}

impl PhysicsConfig {
    /// Refuses settings out of their ranges, naming the setting.
    pub fn validate(&self) -> Result<(), PhysicsError> {
        self.electrodes.validate()?;
        if self.object_panels < proximity3d_physics::panelize::MIN_PANELS {
            return Err(PhysicsError::Setting {
                name: "object_panels",
                value: self.object_panels.to_string(),
                reason: format!(
                    "at least {} panels are needed for a closed object",
                    proximity3d_physics::panelize::MIN_PANELS
                ),
            });
        }
        if !(self.eps_r.is_finite() && self.eps_r >= 1.0) {
            return Err(PhysicsError::Setting {
                name: "eps_r",
                value: self.eps_r.to_string(),
                reason: "the relative permittivity must be finite and ≥ 1".into(),
            });
        }
        Ok(())
    }
}

/// A sensor's electrostatic model: its electrodes factored once, and its baseline.
pub struct PhysicsModel {
    /// The settings.
    pub config: PhysicsConfig,
    system: SensorSystem,
}

/// One object's physics fields.
#[derive(Debug, Clone)]
pub struct PhysicsFields {
    /// C_j per view, in proximity units.
    pub fields: Vec<Vec<f32>>,
    /// C̃ and C0.
    pub raw: RawCapacitance,
    /// GMRES iterations per view.
    pub iterations: Vec<usize>,
    /// Panels of the decimated object.
    pub object_panels: usize,
}

impl PhysicsModel {
    /// The model of `sensor` (a grid manifold) with `config`.
    pub fn new(sensor: &SensingManifold, config: PhysicsConfig) -> Result<Self, PhysicsError> {
        config.validate()?;
        let electrodes = layout(sensor, &config.electrodes)?;
        let system = SensorSystem::new(electrodes, config.eps_r)?;
        Ok(PhysicsModel { config, system })
    }

    /// C0_j, each site's capacitance with no object (F).
    pub fn baseline(&self) -> &[f64] {
        &self.system.baseline
    }

    /// Electrode panels.
    pub fn electrode_panels(&self) -> usize {
        self.system.panels()
    }

    /// The fields of `mesh` (object frame, metres, closed) at `poses`; `on_view`
    /// is called after each view (for progress).
    pub fn fields(
        &self,
        mesh: &TriMesh,
        poses: &[Pose],
        on_view: &dyn Fn(),
    ) -> Result<PhysicsFields, PhysicsError> {
        let mesh = to_budget(mesh, self.config.object_panels)?;
        let object = ObjectSystem::new(&Conductor::closed("object", mesh, 0)?)?;
        let c0 = &self.system.baseline;
        let (mut fields, mut capacitance, mut iterations) = (Vec::new(), Vec::new(), Vec::new());
        for pose in poses {
            // p_s = R̄ᵀ (p_o − b): the object into the sensor frame.
            let r = pose.rotation.transpose();
            let v = self
                .system
                .view(&object, r, -(r * pose.translation), self.config.object)?;
            fields.push(
                v.sites
                    .iter()
                    .zip(c0)
                    .map(|(c, c0)| ((c - c0).abs() / c0).min(1.0) as f32)
                    .collect(),
            );
            capacitance.push(v.sites);
            iterations.push(v.iterations);
            on_view();
        }
        Ok(PhysicsFields {
            fields,
            raw: RawCapacitance {
                capacitance,
                baseline: c0.clone(),
            },
            iterations,
            object_panels: object.panels(),
        })
    }
}
