//! The plant backend as command-line flags: `--backend beam|solid` and the solid's settings.

use fe_plant::{Backend, SolidMesh, SolidSettings};

use crate::DatagenError;

/// Which model bends the webbing, and the CalculiX solid's settings (DESIGN.md).
///
/// Every flag is optional and overrides the base (the defaults, or the `backend` key and the
/// `[solid]` table of a `--config` file).
#[derive(Debug, Clone, Default, clap::Args)]
#[command(about = None, long_about = None)]
pub struct BackendArgs {
    /// Plant backend: `beam` (the fiber beam, default) or `solid` (a 3-D C3D20R model run
    /// through CalculiX's `ccx`, about 10-60 s a bend).
    #[arg(long, value_parser = ["beam", "solid"])]
    pub backend: Option<String>,
    /// Solid mesh: element divisions along the length, across the half width and through the
    /// thickness (default 24x2x8).
    #[arg(long)]
    pub solid_mesh: Option<String>,
    /// Threads of each `ccx` run (default 1: a dataset runs one plant per worker thread).
    #[arg(long)]
    pub solid_threads: Option<usize>,
    /// Initial and largest increments per loading step of the solid (default 10).
    #[arg(long)]
    pub solid_increments: Option<usize>,
    /// The CalculiX binary (default `ccx` on the PATH).
    #[arg(long)]
    pub ccx: Option<String>,
    /// Keep every solid run's folder (deck and results) under this folder.
    #[arg(long)]
    pub solid_keep: Option<std::path::PathBuf>,
    /// Longest one `ccx` run may take, in seconds, before the bend fails (default 3600).
    #[arg(long)]
    pub solid_timeout_s: Option<f64>,
}

impl BackendArgs {
    /// `(backend, solid)` with these flags applied and the solid's settings validated.
    pub fn apply(
        &self,
        backend: Backend,
        solid: SolidSettings,
    ) -> Result<(Backend, SolidSettings), DatagenError> {
        let backend = match &self.backend {
            Some(b) => b.parse().map_err(|reason| DatagenError::Flag {
                flag: "backend",
                reason,
            })?,
            None => backend,
        };
        let mut solid = solid;
        if let Some(m) = &self.solid_mesh {
            solid.mesh = m
                .parse::<SolidMesh>()
                .map_err(|reason| DatagenError::Flag {
                    flag: "solid-mesh",
                    reason,
                })?;
        }
        if let Some(n) = self.solid_threads {
            solid.threads = n;
        }
        if let Some(n) = self.solid_increments {
            solid.loading_increments = n;
        }
        if let Some(c) = &self.ccx {
            solid.ccx = c.clone();
        }
        if let Some(t) = self.solid_timeout_s {
            solid.timeout_s = t;
        }
        if let Some(dir) = &self.solid_keep {
            solid.work_dir = Some(dir.clone());
            solid.keep_files = true;
        }
        validate_solid(&solid)?;
        Ok((backend, solid))
    }
}

/// Validates the solid's settings, naming the flag of an invalid field.
pub(crate) fn validate_solid(solid: &SolidSettings) -> Result<(), DatagenError> {
    solid.validate().map_err(|e| match e {
        fe_plant::FeError::InvalidConfig { field, reason } => DatagenError::Flag {
            flag: match field {
                "solid.mesh.length" | "solid.mesh.half_width" | "solid.mesh.thickness" => {
                    "solid-mesh"
                }
                "solid.threads" => "solid-threads",
                "solid.loading_increments" => "solid-increments",
                "solid.ccx" => "ccx",
                "solid.timeout_s" => "solid-timeout-s",
                _ => "config",
            },
            reason: format!("{reason} (config field `{field}`)"),
        },
        other => DatagenError::Flag {
            flag: "config",
            reason: other.to_string(),
        },
    })
}
