//! The dataset as the harness reads it: triplets, the Gardiner constant and the plant that
//! made them.

use std::path::{Path, PathBuf};

use datagen::dataset::{self, Triplet, META_FILE};
use fe_plant::PlantConfig;
use mpc::Sample;

use crate::BenchError;

/// Triplets with the plant they came from.
#[derive(Debug, Clone)]
pub struct Data {
    /// The CSV file.
    pub path: PathBuf,
    /// Rows in file order.
    pub rows: Vec<Triplet>,
    /// The plant (from `meta.json`, with any plant flags applied).
    pub plant: PlantConfig,
    /// Gardiner constant `c` of that plant \[rad\].
    pub c: f64,
    /// SHA-256 of the CSV from `meta.json`, when there is one.
    pub sha256: Option<String>,
    /// Where `c` came from (`meta.json` or flags).
    pub c_source: String,
}

impl Data {
    /// The rows as model training samples.
    pub fn samples(&self) -> Vec<Sample> {
        self.rows
            .iter()
            .map(|r| Sample {
                x: r.x_k,
                u: r.u_k,
                x_next: r.x_next,
            })
            .collect()
    }
}

/// Reads `file` (a `triplets.csv`). With a `meta.json` beside it the dataset is checked against
/// it (checksum, rows, datagen's sequence structure) and its plant is the data's plant.
/// Without `meta.json` (data from elsewhere) only the file format is checked (header, fields,
/// finite values, rows ordered by `(seq, step)`; sequences may start bent and steps may skip),
/// and DESIGN.md's default webbing defines `c` unless [`Data::with_plant`] replaces it.
pub fn load(file: &Path) -> Result<Data, BenchError> {
    let dir = file
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let meta_path = dir.join(META_FILE);
    let is_canonical = file.file_name().is_some_and(|n| n == dataset::CSV_FILE);
    let (rows, plant, sha, source) = if meta_path.exists() && is_canonical {
        let ds = dataset::load(dir)?;
        (
            ds.rows,
            ds.meta.plant,
            Some(ds.meta.csv_sha256),
            format!("{}", meta_path.display()),
        )
    } else {
        // Data from elsewhere: the file format, not datagen's sequence structure.
        (
            dataset::read_csv_with(file, dataset::Checks::Format)?,
            PlantConfig::default(),
            None,
            "DESIGN.md default webbing (no meta.json beside the data)".into(),
        )
    };
    if rows.is_empty() {
        return Err(BenchError::Input(format!("{}: no rows", file.display())));
    }
    Ok(Data {
        path: file.to_path_buf(),
        rows,
        c: plant.gardiner_c(),
        plant,
        sha256: sha,
        c_source: source,
    })
}

impl Data {
    /// The same triplets with `plant` (the plant flags applied to [`Data::plant`]) as their
    /// plant: the *matched* study's plant and Gardiner constant, `c` derived from it.
    pub fn with_plant(self, plant: PlantConfig) -> Data {
        let c_source = if self.sha256.is_some() {
            format!("{} with plant flags", self.c_source)
        } else {
            "plant flags".into()
        };
        Data {
            c: plant.gardiner_c(),
            plant,
            c_source,
            ..self
        }
    }
}
