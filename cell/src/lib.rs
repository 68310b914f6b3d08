//! # cell
//!
//! The controller as a service for the robot cell. A robot program asks, once per bend, "the
//! webbing now measures 14.2 deg, what do I bend next?" over HTTP/JSON ([`server`]); every
//! measurement and every decision is journaled in SQLite before the reply ([`journal`]), and
//! a session's decisions are a pure function of its journal ([`session::replay`]), so a
//! restart, a retried request or a power cut between two bends changes no answer.
//!
//! The stack is axum on tokio (well kept, small handlers, body limits and extractors that
//! the service turns into JSON errors), rusqlite with SQLite bundled (no system library to
//! install), and ureq for the robot-side client [`drive`] (blocking, no TLS on the cell's
//! loopback or LAN).

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use mpc::select::Models;
use mpc::{Gardiner, GpEnhanced};
use serde::{Deserialize, Serialize};

pub mod api;
pub mod drive;
pub mod journal;
pub mod load;
pub mod server;
pub mod session;
pub mod status;

/// The address `cell serve` listens on by default.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8750";

/// The service's URL the robot-side commands (`cell drive`, `cell load`) call by default.
pub const DEFAULT_URL: &str = "http://127.0.0.1:8750";

/// Errors of the cell.
#[derive(Debug, thiserror::Error)]
pub enum CellError {
    /// A request or setting field out of range.
    #[error("{field}: {what}")]
    Field {
        /// The field.
        field: &'static str,
        /// What is wrong with it.
        what: String,
    },
    /// A request id reused with another body.
    #[error("{0}")]
    Conflict(String),
    /// A measurement after the session finished (its index).
    #[error("measurement {0} comes after the session finished")]
    Finished(usize),
    /// The controller.
    #[error(transparent)]
    Mpc(#[from] mpc::MpcError),
    /// The journal.
    #[error("journal: {0}")]
    Journal(String),
    /// A file or the network.
    #[error("{0}")]
    Io(String),
    /// The FE plant (`cell drive`).
    #[error(transparent)]
    Plant(#[from] fe_plant::FeError),
    /// The dataset the default model is trained on.
    #[error(transparent)]
    Data(#[from] datagen::DatagenError),
    /// A broken invariant.
    #[error("internal: {0}")]
    Internal(String),
}

/// `cell serve`'s settings: its flags and the keys of its TOML file (flags over the file).
#[derive(Debug, Clone, PartialEq, clap::Args, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServeConfig {
    /// Address to listen on (port 0: any free port, printed on start).
    #[arg(long, default_value_t = ServeConfig::default().addr)]
    pub addr: String,
    /// The journal (SQLite).
    #[arg(long, default_value_os_t = ServeConfig::default().db)]
    pub db: PathBuf,
    /// The file holding the bearer token (not readable by others).
    #[arg(long = "token-file", default_value_os_t = ServeConfig::default().token_file)]
    pub token_file: PathBuf,
    /// A trained model (`cell train` writes one) [default: train on `data`].
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// The dataset the default model is trained on (`meta.json` beside it gives `c`).
    #[arg(long, default_value_os_t = ServeConfig::default().data)]
    pub data: PathBuf,
    /// A folder of trained models (`cell train` writes them) that a session may name with
    /// `model: NAME.json`; none: a session may only use the served model.
    #[arg(long = "models-dir")]
    pub models_dir: Option<PathBuf>,
    /// Serve the status page (`GET /`) without the token; refused unless `addr` is a
    /// loopback address (otherwise the page asks for the token once and keeps a read-only
    /// cookie).
    #[arg(long = "public-status")]
    pub public_status: bool,
}

impl Default for ServeConfig {
    fn default() -> Self {
        Self {
            addr: DEFAULT_ADDR.into(),
            db: PathBuf::from("cell.sqlite"),
            token_file: PathBuf::from("TOKEN"),
            model: None,
            data: PathBuf::from("data/triplets.csv"),
            models_dir: None,
            public_status: false,
        }
    }
}

impl ServeConfig {
    /// The address to listen on, checked: a public status page only on loopback.
    pub fn socket_addr(&self) -> Result<SocketAddr, CellError> {
        let addr: SocketAddr = self.addr.parse().map_err(|e| CellError::Field {
            field: "addr",
            what: format!("'{}': {e}", self.addr),
        })?;
        if self.public_status && !addr.ip().is_loopback() {
            return Err(CellError::Field {
                field: "public_status",
                what: format!(
                    "the status page shows every session's angles: it is public only on a \
                     loopback address (127.0.0.1, ::1), not on {addr}; drop --public-status \
                     and sign in at the page with the token"
                ),
            });
        }
        Ok(addr)
    }

    /// Reads a (possibly partial) TOML file.
    pub fn read(path: &Path) -> Result<Self, CellError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| CellError::Io(format!("{}: {e}", path.display())))?;
        toml::from_str(&text).map_err(|e| CellError::Io(format!("{}: {e}", path.display())))
    }
}

/// Trains the default model on the dataset at `csv` (its folder's `meta.json` gives the
/// plant and so `c`): the GP-enhanced model the main job trains.
pub fn train_default(csv: &Path) -> Result<GpEnhanced, CellError> {
    train_with(csv, false, &TrainSettings::default())
}

/// The history-aware model (`gph` controller ids): the main job's, inputs `[x, u, h]`, each
/// row's history `h` from the file's `loaded_max_k_rad` column or its sequence replayed from
/// flat (datagen's sequences start flat).
pub fn train_default_history(csv: &Path) -> Result<GpEnhanced, CellError> {
    train_with(csv, true, &TrainSettings::default())
}

/// How `cell train` fits its model: the GP (exact, sparse or auto, with its inducing inputs)
/// and the restarts; the defaults are the main job's control model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainSettings {
    /// The GP and its inducing inputs.
    pub fit: mpc::GpFit,
    /// Seeded restarts of the fit.
    pub restarts: usize,
}

impl Default for TrainSettings {
    fn default() -> Self {
        Self {
            fit: mpc::GpFit::default(),
            restarts: GpEnhanced::DEFAULT_RESTARTS,
        }
    }
}

/// The model of the dataset at `csv` (its folder's `meta.json` gives the plant and so `c`),
/// history-aware or not, fitted as `s` says.
pub fn train_with(csv: &Path, history: bool, s: &TrainSettings) -> Result<GpEnhanced, CellError> {
    let dir = csv
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let ds = datagen::dataset::load(dir)?;
    let samples: Vec<mpc::Sample> = ds
        .rows
        .iter()
        .map(|r| mpc::Sample {
            x: r.x_k,
            u: r.u_k,
            x_next: r.x_next,
        })
        .collect();
    if s.fit.inducing == 0 {
        return Err(CellError::Field {
            field: "--inducing",
            what: "the sparse GP needs at least 1 inducing input".into(),
        });
    }
    // The main job's control model: mpc's default seed.
    let mut opts = GpEnhanced::default_options(GpEnhanced::DEFAULT_SEED);
    opts.restarts = s.restarts;
    let g = Gardiner::new(ds.meta.plant.gardiner_c())?;
    if !history {
        return Ok(GpEnhanced::train_fit(
            g,
            &samples,
            None,
            GpEnhanced::default_kernel(),
            &opts,
            s.fit,
        )?);
    }
    // A generated dataset's sequences start flat, so its histories are always known.
    let h = datagen::dataset::histories(&ds.rows).map_err(|i| CellError::Field {
        field: "data",
        what: format!("row {} has no known plastic history", i + 2),
    })?;
    Ok(GpEnhanced::train_fit(
        g,
        &samples,
        Some(&h),
        GpEnhanced::history_kernel(),
        &opts,
        s.fit,
    )?)
}

/// Reads a model `cell train` wrote.
pub fn read_model(path: &Path) -> Result<GpEnhanced, CellError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CellError::Io(format!("{}: {e}", path.display())))?;
    serde_json::from_str(&text)
        .map_err(|e| CellError::Io(format!("{}: not a trained model: {e}", path.display())))
}

/// Reads the bearer token: the file's first line, trimmed; refused when empty or when the
/// file is readable by others than its owner's group (mode `o+r`).
pub fn read_token(path: &Path) -> Result<Vec<u8>, CellError> {
    let io = |e: String| CellError::Io(format!("token file {}: {e}", path.display()));
    let meta = std::fs::metadata(path).map_err(|e| io(e.to_string()))?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = meta.permissions().mode();
        if mode & 0o004 != 0 {
            return Err(io(format!(
                "is readable by everyone (mode {:o}); chmod o-r it",
                mode & 0o777
            )));
        }
    }
    let _ = meta;
    let text = std::fs::read_to_string(path).map_err(|e| io(e.to_string()))?;
    let token = text.lines().next().unwrap_or("").trim();
    if token.len() < 16 {
        return Err(io("the token must have at least 16 characters".into()));
    }
    Ok(token.as_bytes().to_vec())
}

/// Everything `serve` needs, loaded and checked before it listens.
pub fn state(cfg: &ServeConfig) -> Result<Arc<server::AppState>, CellError> {
    let token = read_token(&cfg.token_file)?;
    let status_cookie = status::cookie_value(&token);
    let batch_spread = match &cfg.model {
        Some(_) => None,
        None => datagen::dataset::read_meta(
            cfg.data
                .parent()
                .filter(|p| !p.as_os_str().is_empty())
                .unwrap_or(Path::new(".")),
        )?
        .plant
        .springback_spread(),
    };
    let models = match &cfg.model {
        Some(p) => Models::of(read_model(p)?),
        None => Models {
            gp_history: Some(Arc::new(train_default_history(&cfg.data)?)),
            ..Models::of(train_default(&cfg.data)?)
        },
    };
    let models_dir = match &cfg.models_dir {
        Some(d) => Some(
            d.canonicalize()
                .ok()
                .filter(|c| c.is_dir())
                .ok_or_else(|| CellError::Field {
                    field: "models_dir",
                    what: format!("'{}' is not a folder", d.display()),
                })?,
        ),
        None => None,
    };
    let journal = journal::Journal::open(&cfg.db)?;
    let writer = journal::Writer::start(&cfg.db)?;
    Ok(Arc::new(server::AppState {
        journal: Mutex::new(journal),
        writer,
        models,
        model_path: cfg.model.as_ref().map(|p| p.display().to_string()),
        batch_spread,
        models_dir,
        named: Mutex::new(std::collections::HashMap::new()),
        token,
        status_cookie,
        public_status: cfg.public_status,
        cache: Mutex::new(std::collections::HashMap::new()),
    }))
}

/// Serves until Ctrl-C; prints `listening on ADDR` (the bound address) on stderr once ready.
pub async fn serve(cfg: &ServeConfig) -> Result<(), CellError> {
    let addr = cfg.socket_addr()?;
    let st = state(cfg)?;
    let listener = tokio::net::TcpListener::bind(addr)
        .await
        .map_err(|e| CellError::Io(format!("bind {addr}: {e}")))?;
    let bound = listener
        .local_addr()
        .map_err(|e| CellError::Io(e.to_string()))?;
    eprintln!("cell: listening on {bound}");
    axum::serve(listener, server::router(st))
        .with_graceful_shutdown(async {
            let _ = tokio::signal::ctrl_c().await;
        })
        .await
        .map_err(|e| CellError::Io(format!("serve: {e}")))
}
