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

/// Triplets as model training samples `(x[k], u[k], x[k+1])`.
pub fn samples_of(rows: &[Triplet]) -> Vec<Sample> {
    rows.iter()
        .map(|r| Sample {
            x: r.x_k,
            u: r.u_k,
            x_next: r.x_next,
        })
        .collect()
}

impl Data {
    /// The rows as model training samples.
    pub fn samples(&self) -> Vec<Sample> {
        samples_of(&self.rows)
    }

    /// Each row's plastic history `h[k]` (the webbing's largest loaded angle before the bend,
    /// \[rad\]), what the history-aware model trains on: the file's `loaded_max_k_rad`
    /// column, or, without it, each sequence replayed from the flat virgin webbing
    /// ([`datagen::dataset::add_history`]). Data from elsewhere without the column whose
    /// sequences do not start flat at step 0, or skip a step, has no known history: an error
    /// naming the row.
    pub fn histories(&self) -> Result<Vec<f64>, BenchError> {
        dataset::histories(&self.rows).map_err(|i| {
            let r = &self.rows[i];
            BenchError::Input(format!(
                "{}: row {} (seq {}, step {}): the history-aware model needs the column \
                 loaded_max_k_rad, or sequences that start flat (x_k_rad = 0 at step 0) and \
                 continue bend by bend, to know each webbing's history",
                self.path.display(),
                i + 2,
                r.seq,
                r.step
            ))
        })
    }
}

/// The measurement tolerance data from elsewhere is held to by default \[deg\]: a released
/// angle may lie this far outside `[x_k, x_k + u_k]`. The difference of two readings of the
/// paper's sensor (sd 0.08 deg each) has sd 0.11 deg, so 0.5 deg is 4.4 of its standard
/// deviations (a false refusal about once in 200,000 rows), while a row 2.9 deg past its
/// loaded angle is refused.
pub const MEASUREMENT_TOL_DEG: f64 = 0.5;

/// The source named for `c` when DESIGN.md's default webbing is assumed.
pub const ASSUMED_C_SOURCE: &str = "DESIGN.md default webbing (no meta.json beside the data)";

/// Reads `file` (a `triplets.csv`) as [`load_with`] does, with the default
/// [`MEASUREMENT_TOL_DEG`].
pub fn load(file: &Path) -> Result<Data, BenchError> {
    load_with(file, MEASUREMENT_TOL_DEG)
}

/// Reads `file` (a `triplets.csv`). With a `meta.json` beside it the dataset is checked against
/// it (checksum, rows, datagen's sequence structure, the plant's released-angle range) and its
/// plant is the data's plant. Without `meta.json` (data from elsewhere) the file format is
/// checked (header, fields, finite values, rows ordered by `(seq, step)`; sequences may start
/// bent and steps may skip) and every row is held to the physics that needs no plant
/// ([`dataset::Checks::Measured`]: the released angle between the start and the loaded angle,
/// within `measurement_tol_deg`); DESIGN.md's default webbing then defines `c` unless
/// [`Data::with_plant`] or [`Data::with_c`] replaces it ([`Data::c_assumed`] says so).
pub fn load_with(file: &Path, measurement_tol_deg: f64) -> Result<Data, BenchError> {
    if !(measurement_tol_deg.is_finite() && measurement_tol_deg >= 0.0) {
        return Err(BenchError::Input(format!(
            "--measurement-tol-deg: {measurement_tol_deg} is not a finite angle >= 0"
        )));
    }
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
        let checks = dataset::Checks::Measured {
            tol_rad: measurement_tol_deg.to_radians(),
        };
        (
            dataset::read_csv_with(file, checks)?,
            PlantConfig::default(),
            None,
            ASSUMED_C_SOURCE.into(),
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

    /// The same triplets with the Gardiner constant `c` \[rad\] given by the user
    /// (`--gardiner-c`); the plant stays the one the closed loops run on.
    pub fn with_c(self, c: f64) -> Result<Data, BenchError> {
        if !(c.is_finite() && c > 0.0 && c < 1.0) {
            return Err(BenchError::Input(format!(
                "--gardiner-c: {c} is not a Gardiner constant in (0, 1) rad (c = S L / (E t))"
            )));
        }
        Ok(Data {
            c,
            c_source: "--gardiner-c".into(),
            ..self
        })
    }

    /// Whether `c` is DESIGN.md's default webbing's by assumption (data without `meta.json`,
    /// no plant flags, no `--gardiner-c`).
    pub fn c_assumed(&self) -> bool {
        self.c_source == ASSUMED_C_SOURCE
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(name: &str, text: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("bench-data-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let p = d.join("outside.csv");
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn histories_come_from_the_column_or_the_replay_or_are_refused_by_row() {
        let committed =
            load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/triplets.csv")).unwrap();
        let h = committed.histories().unwrap();
        // The replay: 0 at each sequence's start, then the largest loaded angle so far.
        let mut want = 0.0f64;
        for (r, &h) in committed.rows.iter().zip(&h) {
            if r.step == 0 {
                want = 0.0;
            }
            assert_eq!(h, want);
            want = want.max(r.x_k + r.u_k);
        }
        // A file's own column is taken as it is (data from elsewhere need not start flat).
        let with = write(
            "col",
            &format!(
                "{}\n0,3,0.1,0.05,0.13,0.2\n0,4,0.13,0.02,0.13,0.2\n",
                datagen::dataset::CSV_HEADER_HISTORY
            ),
        );
        assert_eq!(load(&with).unwrap().histories().unwrap(), vec![0.2, 0.2]);
        // Without it, a sequence that starts bent has no known history: named by its row.
        let bent = write(
            "bent",
            &format!(
                "{}\n0,0,0,0.2,0.15\n1,2,0.1,0.05,0.13\n",
                datagen::dataset::CSV_HEADER
            ),
        );
        let e = load(&bent).unwrap().histories().unwrap_err().to_string();
        assert!(
            e.contains("row 3 (seq 1, step 2)") && e.contains("loaded_max_k_rad"),
            "{e}"
        );
    }
}
