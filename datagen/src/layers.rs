//! One settings struct per command, read from defaults, a file and the flags.
//!
//! A command's settings are one struct that derives both `clap::Args` (the flags, their help
//! and their defaults, taken from the struct's `Default`) and serde (its section of the TOML
//! file). The layers are merged by [`over`]: start from the file's section (itself the
//! defaults with the file's keys over them), then every flag **given on the command line**
//! replaces its key. A flag is matched to its key by its clap id, which is the field's name:
//! `prefix:` keeps two flattened fields of one name apart (`#[arg(id = "cv:seed")]` is the
//! key `seed`), and `.` walks into a table (`chance.epsilon` is the key `epsilon` of the
//! table `chance`, a struct flattened into the flags and nested in the file).

use clap::parser::ValueSource;
use clap::ArgMatches;
use serde::de::DeserializeOwned;
use serde::Serialize;

/// `file` with the value of every field of `flags` whose flag was given on the command line
/// (`matches`: the matches of the command that flattened the settings): defaults < file <
/// flags. `section` names the settings in an error (`[eval]`).
pub fn over<T: Serialize + DeserializeOwned + clap::Args>(
    file: &T,
    flags: &T,
    matches: &ArgMatches,
    section: &str,
) -> Result<T, String> {
    let table = |v: &T| match toml::Value::try_from(v) {
        Ok(toml::Value::Table(t)) => Ok(t),
        Ok(_) => Err(format!("[{section}]: the settings are not a table")),
        Err(e) => Err(format!("[{section}]: {e}")),
    };
    let mut merged = table(file)?;
    let given = table(flags)?;
    // Only `T`'s own flags: another struct flattened beside it may reuse a key's name.
    let own = T::augment_args(clap::Command::new("settings"));
    for arg in own.get_arguments() {
        let id = arg.get_id();
        if matches.try_get_raw(id.as_str()).is_err()
            || matches.value_source(id.as_str()) != Some(ValueSource::CommandLine)
        {
            continue;
        }
        let path = id.as_str().rsplit(':').next().unwrap_or(id.as_str());
        let keys: Vec<&str> = path.split('.').collect();
        if let Some(v) = lookup(&given, &keys) {
            insert(&mut merged, &keys, v.clone());
        }
    }
    toml::Value::Table(merged)
        .try_into()
        .map_err(|e: toml::de::Error| format!("[{section}]: {}", e.message()))
}

/// The value at `keys` in nested tables.
fn lookup<'a>(t: &'a toml::Table, keys: &[&str]) -> Option<&'a toml::Value> {
    match keys {
        [] => None,
        [k] => t.get(*k),
        [k, rest @ ..] => t.get(*k)?.as_table().and_then(|t| lookup(t, rest)),
    }
}

/// Sets the value at `keys` in nested tables, making the tables on the way.
fn insert(t: &mut toml::Table, keys: &[&str], v: toml::Value) {
    match keys {
        [] => {}
        [k] => {
            t.insert((*k).to_string(), v);
        }
        [k, rest @ ..] => {
            let e = t
                .entry((*k).to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            if !e.is_table() {
                *e = toml::Value::Table(toml::Table::new());
            }
            if let Some(inner) = e.as_table_mut() {
                insert(inner, rest, v);
            }
        }
    }
}

/// Parses the command line into `P` (bad flags exit with clap's message, code 2), with the
/// matches of the subcommand that was run (the top level's without one): what [`over`] and
/// [`given`] read to tell the flags given from their defaults.
pub fn parse<P: clap::Parser>() -> (P, ArgMatches) {
    let matches = P::command().get_matches();
    let cli = P::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    let run = matches
        .subcommand()
        .map_or_else(|| matches.clone(), |(_, m)| m.clone());
    (cli, run)
}

/// Whether the flag `id` was given on the command line (not taken from its default).
pub fn given(matches: &ArgMatches, id: &str) -> bool {
    matches
        .try_get_raw(id)
        .is_ok_and(|_| matches.value_source(id) == Some(ValueSource::CommandLine))
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::{Args, FromArgMatches};
    use serde::Deserialize;

    #[derive(Debug, Clone, PartialEq, Args, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    struct S {
        /// A number.
        #[arg(long, default_value_t = S::default().a)]
        a: f64,
        /// A list.
        #[arg(long, value_delimiter = ',', default_values_t = S::default().b)]
        b: Vec<u32>,
        /// Optional.
        #[arg(long)]
        c: Option<usize>,
        /// A seed kept apart from another struct's.
        #[arg(id = "s:seed", long = "s-seed", default_value_t = S::default().seed)]
        seed: u64,
        #[command(flatten)]
        inner: Inner,
    }

    #[derive(Debug, Clone, Copy, PartialEq, Args, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    struct Inner {
        /// A nested number.
        #[arg(id = "inner.x", long = "x", default_value_t = Inner::default().x)]
        x: f64,
        /// Another.
        #[arg(id = "inner.y", long = "y", default_value_t = Inner::default().y)]
        y: f64,
    }

    impl Default for Inner {
        fn default() -> Self {
            Self { x: 1.0, y: 2.0 }
        }
    }

    impl Default for S {
        fn default() -> Self {
            Self {
                a: 1.5,
                b: vec![1, 2],
                c: None,
                seed: 7,
                inner: Inner::default(),
            }
        }
    }

    fn run(file: &str, argv: &[&str]) -> Result<S, String> {
        let cmd = S::augment_args(clap::Command::new("t"));
        let m = cmd
            .try_get_matches_from(std::iter::once("t").chain(argv.iter().copied()))
            .map_err(|e| e.to_string())?;
        let flags = S::from_arg_matches(&m).map_err(|e| e.to_string())?;
        let base: S = toml::from_str(file).map_err(|e| e.to_string())?;
        over(&base, &flags, &m, "s")
    }

    #[test]
    fn defaults_then_the_file_then_the_flags() {
        assert_eq!(run("", &[]).unwrap(), S::default());
        let f = run("a = 3.0\nb = [9]\nc = 4\nseed = 1\n", &[]).unwrap();
        assert_eq!((f.a, f.b.clone(), f.c, f.seed), (3.0, vec![9], Some(4), 1));
        // A flag given with the default's value still replaces the file's.
        let g = run(
            "a = 3.0\nb = [9]\nseed = 1\n",
            &["--a", "1.5", "--b", "5,6", "--s-seed", "2"],
        )
        .unwrap();
        assert_eq!((g.a, g.b, g.c, g.seed), (1.5, vec![5, 6], None, 2));
        let h = run("c = 4\n", &["--c", "8"]).unwrap();
        assert_eq!(h.c, Some(8));
        // A nested table: the flag replaces its key, the file keeps the others.
        let n = run("[inner]\ny = 5.0\n", &["--x", "3"]).unwrap();
        assert_eq!(n.inner, Inner { x: 3.0, y: 5.0 });
    }

    #[test]
    fn a_bad_flag_or_key_is_named() {
        let e = run("", &["--a", "x"]).unwrap_err();
        assert!(e.contains("--a"), "{e}");
        let e = run("d = 1\n", &[]).unwrap_err();
        assert!(e.contains('d'), "{e}");
    }
}
