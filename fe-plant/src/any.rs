//! The plant a caller chose: the beam (default) or the CalculiX solid, behind one interface.

use serde::{Deserialize, Serialize};

use crate::config::PlantConfig;
use crate::error::FeError;
use crate::plant::{BendOutcome, BendingPlant, EndPose};
use crate::solid::{SolidPlant, SolidSettings};

/// Which model of the webbing bends (`--backend`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Backend {
    /// The corotational fiber beam ([`BendingPlant`]), the default.
    #[default]
    Beam,
    /// The 3-D C3D20R solid through CalculiX ([`SolidPlant`]).
    Solid,
}

impl Backend {
    /// The id used on command lines and in files.
    pub fn id(self) -> &'static str {
        match self {
            Backend::Beam => "beam",
            Backend::Solid => "solid",
        }
    }
}

impl std::fmt::Display for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.id())
    }
}

impl std::str::FromStr for Backend {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "beam" => Ok(Backend::Beam),
            "solid" => Ok(Backend::Solid),
            other => Err(format!(
                "unknown backend '{other}' (expected 'beam' or 'solid')"
            )),
        }
    }
}

/// A webbing on either backend, with its plastic history.
#[derive(Debug, Clone)]
pub enum AnyPlant {
    /// The beam plant.
    Beam(BendingPlant),
    /// The solid plant.
    Solid(SolidPlant),
}

impl AnyPlant {
    /// A virgin, flat webbing of `config` on `backend` (`solid` is used by the solid only).
    pub fn new(
        config: PlantConfig,
        backend: Backend,
        solid: &SolidSettings,
    ) -> Result<Self, FeError> {
        Ok(match backend {
            Backend::Beam => AnyPlant::Beam(BendingPlant::new(config)?),
            Backend::Solid => AnyPlant::Solid(SolidPlant::new(config, solid.clone())?),
        })
    }

    /// Which backend this is.
    pub fn backend(&self) -> Backend {
        match self {
            AnyPlant::Beam(_) => Backend::Beam,
            AnyPlant::Solid(_) => Backend::Solid,
        }
    }

    /// The plant's configuration.
    pub fn config(&self) -> &PlantConfig {
        match self {
            AnyPlant::Beam(p) => p.config(),
            AnyPlant::Solid(p) => p.config(),
        }
    }

    /// Current released angle `x[k]` \[rad\].
    pub fn angle(&self) -> f64 {
        match self {
            AnyPlant::Beam(p) => p.angle(),
            AnyPlant::Solid(p) => p.angle(),
        }
    }

    /// Bends applied so far.
    pub fn bends(&self) -> usize {
        match self {
            AnyPlant::Beam(p) => p.bends(),
            AnyPlant::Solid(p) => p.bends(),
        }
    }

    /// The released end pose.
    pub fn end_pose(&self) -> EndPose {
        match self {
            AnyPlant::Beam(p) => p.end_pose(),
            AnyPlant::Solid(p) => p.end_pose(),
        }
    }

    /// Plastic work so far \[J\] (the solid's: the gripper's net work, see
    /// [`SolidPlant::bend`]).
    pub fn plastic_work(&self) -> f64 {
        match self {
            AnyPlant::Beam(p) => p.plastic_work(),
            AnyPlant::Solid(p) => p.plastic_work(),
        }
    }

    /// Applies bend `u` \[rad\] and releases; on error the plant keeps its state.
    pub fn bend(&mut self, u: f64) -> Result<BendOutcome, FeError> {
        match self {
            AnyPlant::Beam(p) => p.bend(u),
            AnyPlant::Solid(p) => p.bend(u),
        }
    }
}
