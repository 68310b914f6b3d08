//! `datagen generate`, `merge`, `check`, `print-config`: determinism across thread counts,
//! shards, configs, atomic writes, lost sequences and bad input.
use std::path::{Path, PathBuf};

use datagen::dataset::{self, CSV_FILE, META_FILE};
use datagen::generate::{run, GenerateConfig, Progress, Shard};

mod common;
use common::datagen;

/// A fresh, empty folder for one test.
fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("datagen-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn leftovers(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect()
}

#[test]
fn rows_do_not_depend_on_the_thread_count() {
    let base = GenerateConfig {
        samples: 60,
        ..GenerateConfig::default()
    };
    let csv = |threads| {
        let cfg = GenerateConfig {
            threads,
            ..base.clone()
        };
        dataset::csv_bytes(&run(&cfg, None, Progress::Quiet).unwrap().rows)
    };
    let one = csv(1);
    assert_eq!(one, csv(2));
    assert_eq!(one, csv(3));
}

#[test]
fn default_run_writes_a_valid_dataset_identical_for_1_and_2_threads() {
    let d = scratch("default");
    let (a, b) = (d.join("t1"), d.join("t2"));
    let (code, stdout, stderr) = datagen(&["--out", s(&a), "--threads", "1"]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("238 rows"), "{stdout}");
    let (code, _, stderr) = datagen(&["generate", "--out", s(&b), "--threads", "2", "-q"]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stderr.is_empty(), "--quiet prints nothing: {stderr}");
    let ca = std::fs::read(a.join(CSV_FILE)).unwrap();
    assert_eq!(ca, std::fs::read(b.join(CSV_FILE)).unwrap());
    assert!(ca.starts_with(b"seq,step,x_k_rad,u_k_rad,x_next_rad\n"));

    let ds = dataset::load(&a).unwrap();
    assert_eq!(ds.rows.len(), 238);
    // The metadata too is byte-identical for any thread count (no timings in it).
    assert_eq!(
        std::fs::read(a.join(dataset::META_FILE)).unwrap(),
        std::fs::read(b.join(dataset::META_FILE)).unwrap()
    );
    assert_eq!(ds.meta.csv_sha256, dataset::sha256_hex(&ca));
    assert!(ds.meta.lost.is_empty());
    // The plan: every loaded angle within 35 deg, inputs within [-10, 30] deg, reverse bends
    // present, sequences of 1 to 6 bends.
    for r in &ds.rows {
        assert!((r.x_k + r.u_k).abs() <= 35f64.to_radians() + 1e-12, "{r:?}");
        assert!(
            r.u_k >= -10f64.to_radians() && r.u_k <= 30f64.to_radians(),
            "{r:?}"
        );
        assert!(r.step < 6);
    }
    let sum = dataset::summarize(&ds.rows, ds.meta.gardiner_c_rad);
    assert!(
        sum.reverse_fraction > 0.03 && sum.reverse_fraction < 0.2,
        "{sum:?}"
    );
    let (code, stdout, _) = datagen(&["check", s(&a)]);
    assert_eq!(code, 0);
    assert!(stdout.contains("rows 238"), "{stdout}");
    assert!(stdout.contains("RMS residual against Gardiner"), "{stdout}");
}

#[test]
fn shards_hold_the_single_run_rows_and_merge_back_byte_identical() {
    let d = scratch("shards");
    let (code, _, e) = datagen(&["--out", s(&d.join("all")), "--samples", "90", "-q"]);
    assert_eq!(code, 0, "{e}");
    let whole = std::fs::read(d.join("all").join(CSV_FILE)).unwrap();
    let all = dataset::load(&d.join("all")).unwrap();
    let mut dirs = Vec::new();
    for k in 1..=3 {
        let dir = d.join(format!("shard{k}"));
        let spec = format!("{k}/3");
        let (code, _, e) = datagen(&["--out", s(&dir), "--samples", "90", "--shard", &spec, "-q"]);
        assert_eq!(code, 0, "{e}");
        let part = dataset::load(&dir).unwrap();
        let sh = part.meta.shard.unwrap();
        let expect: Vec<_> = all
            .rows
            .iter()
            .filter(|r| r.seq >= sh.first_seq && r.seq < sh.end_seq)
            .copied()
            .collect();
        assert!(!expect.is_empty());
        assert_eq!(part.rows, expect, "shard {k} rows equal the single run's");
        dirs.push(dir);
    }
    // Merge in a scrambled order.
    let merged = d.join("merged");
    let (code, stdout, e) = datagen(&[
        "merge",
        s(&dirs[2]),
        s(&dirs[0]),
        s(&dirs[1]),
        "--out",
        s(&merged),
    ]);
    assert_eq!(code, 0, "{e}");
    assert!(stdout.contains("merged 3 shards"), "{stdout}");
    assert_eq!(std::fs::read(merged.join(CSV_FILE)).unwrap(), whole);
    let m = dataset::load(&merged).unwrap().meta;
    assert_eq!(m.shard, None);
    assert_eq!(m.csv_sha256, all.meta.csv_sha256);

    // A missing shard, a duplicated shard, a shard of another run.
    let (code, _, e) = datagen(&["merge", s(&dirs[0]), s(&dirs[1]), "--out", s(&d.join("x"))]);
    assert_eq!(code, 2);
    assert!(e.contains("shard 3/3 is missing"), "{e}");
    let (code, _, e) = datagen(&[
        "merge",
        s(&dirs[0]),
        s(&dirs[0]),
        s(&dirs[1]),
        "--out",
        s(&d.join("x")),
    ]);
    assert_eq!(code, 2);
    assert!(e.contains("given twice"), "{e}");
    let other = d.join("other");
    datagen(&[
        "--out",
        s(&other),
        "--samples",
        "90",
        "--seed",
        "7",
        "--shard",
        "3/3",
        "-q",
    ]);
    let (code, _, e) = datagen(&[
        "merge",
        s(&dirs[0]),
        s(&dirs[1]),
        s(&other),
        "--out",
        s(&d.join("x")),
    ]);
    assert_eq!(code, 2);
    assert!(e.contains("different run"), "{e}");
    assert!(
        !d.join("x").join(CSV_FILE).exists(),
        "nothing written on error"
    );
}

#[test]
fn shard_ranges_cover_every_sequence_once() {
    for n in 1..=7 {
        let mut next = 0;
        for k in 1..=n {
            let r = Shard { index: k, count: n }.range(20);
            assert_eq!(r.start, next);
            next = r.end;
        }
        assert_eq!(next, 20);
    }
}

#[test]
fn print_config_round_trips_and_flags_override_the_file() {
    let d = scratch("config");
    let (code, toml, _) = datagen(&["print-config"]);
    assert_eq!(code, 0);
    let cfg = GenerateConfig::from_toml(Path::new("x"), &toml).unwrap();
    assert_eq!(cfg, GenerateConfig::default());

    let file = d.join("study.toml");
    std::fs::write(&file, toml.replace("samples = 238", "samples = 20")).unwrap();
    let (code, out, e) = datagen(&[
        "print-config",
        "--config",
        s(&file),
        "--thickness-mm",
        "0.8",
    ]);
    assert_eq!(code, 0, "{e}");
    let cfg = GenerateConfig::from_toml(Path::new("x"), &out).unwrap();
    assert_eq!(cfg.samples, 20, "from the file");
    assert_eq!(cfg.plant.thickness, 0.8e-3, "from the flag");

    let (code, _, e) = datagen(&[
        "--config",
        s(&file),
        "--out",
        s(&d.join("o")),
        "--samples",
        "12",
        "-q",
    ]);
    assert_eq!(code, 0, "{e}");
    assert_eq!(dataset::load(&d.join("o")).unwrap().rows.len(), 12);

    std::fs::write(&file, format!("colour = \"red\"\n{toml}")).unwrap();
    let (code, _, e) = datagen(&["--config", s(&file)]);
    assert_eq!(code, 2);
    assert!(e.contains("unknown field `colour`"), "{e}");
    std::fs::write(&file, toml.replace("max_bends = 6", "max_bends = 0")).unwrap();
    let (code, _, e) = datagen(&["--config", s(&file), "--out", s(&d.join("p"))]);
    assert_eq!(code, 2);
    assert!(e.contains("plan.max_bends"), "{e}");
    assert!(!d.join("p").join(CSV_FILE).exists());
}

/// A config whose solver cannot converge on plastic bends: every sequence is lost at its first
/// plastic bend.
fn failing_config(dir: &Path) -> PathBuf {
    let mut cfg = GenerateConfig::default();
    cfg.plant.solver.max_iterations = 2;
    cfg.plant.solver.max_cutbacks = 0;
    let f = dir.join("failing.toml");
    std::fs::write(&f, cfg.to_toml()).unwrap();
    f
}

#[test]
fn failed_bends_end_their_sequence_cleanly_and_are_counted() {
    let d = scratch("lost");
    let f = failing_config(&d);
    let out = d.join("o");
    // Losing most sequences needs the user's explicit --max-lost (the default allows a quarter).
    let (code, _, e) = datagen(&[
        "--config",
        s(&f),
        "--out",
        s(&out),
        "-q",
        "--max-lost",
        "1000",
    ]);
    assert_eq!(code, 0, "{e}");
    assert!(e.contains("sequences lost to FE failures"), "{e}");
    assert!(e.contains("no convergence"), "{e}");
    let ds = dataset::load(&out).unwrap();
    assert!(!ds.meta.lost.is_empty());
    // Every row kept is a converged bend: it matches the same bend on a healthy plant.
    let healthy = run(&GenerateConfig::default(), None, Progress::Quiet)
        .unwrap()
        .rows;
    for r in &ds.rows {
        let h = healthy
            .iter()
            .find(|h| h.seq == r.seq && h.step == r.step)
            .unwrap();
        assert!((h.x_next - r.x_next).abs() < 1e-9, "{r:?} vs {h:?}");
    }
    for l in &ds.meta.lost {
        assert_eq!(ds.rows.iter().filter(|r| r.seq == l.seq).count(), l.step);
    }
}

#[test]
fn a_failed_run_leaves_the_previous_dataset_untouched() {
    let d = scratch("atomic");
    let out = d.join("data");
    let (code, _, e) = datagen(&["--out", s(&out), "--samples", "30", "-q"]);
    assert_eq!(code, 0, "{e}");
    let csv = std::fs::read(out.join(CSV_FILE)).unwrap();
    let meta = std::fs::read(out.join(META_FILE)).unwrap();

    // Too many FE failures: the run fails after the FE work, before writing.
    let f = failing_config(&d);
    let (code, _, e) = datagen(&["--config", s(&f), "--out", s(&out), "--max-lost", "0", "-q"]);
    assert_eq!(code, 2);
    assert!(e.contains("--max-lost"), "{e}");
    assert_eq!(std::fs::read(out.join(CSV_FILE)).unwrap(), csv);
    assert_eq!(std::fs::read(out.join(META_FILE)).unwrap(), meta);
    assert!(leftovers(&out).is_empty(), "{:?}", leftovers(&out));

    // The second file cannot be written: the first must not be replaced either.
    let blocked = d.join("blocked");
    std::fs::create_dir_all(blocked.join(META_FILE)).unwrap();
    std::fs::write(blocked.join(CSV_FILE), b"previous").unwrap();
    let (code, _, e) = datagen(&["--out", s(&blocked), "--samples", "10", "-q"]);
    assert_eq!(code, 2);
    assert!(e.contains("meta.json"), "{e}");
    assert_eq!(std::fs::read(blocked.join(CSV_FILE)).unwrap(), b"previous");
    // No temporary file is left; the checkpoint of the finished FE work is kept on purpose,
    // so that the run, once the folder is fixed, writes without redoing it.
    let checkpoint = datagen::checkpoint::CHECKPOINT_FILE;
    assert_eq!(leftovers(&blocked), vec![checkpoint.to_string()]);
    std::fs::remove_dir(blocked.join(META_FILE)).unwrap();
    let (code, _, e) = datagen(&["--out", s(&blocked), "--samples", "10"]);
    assert_eq!(code, 0, "{e}");
    assert!(e.contains("resumed"), "{e}");
    assert!(leftovers(&blocked).is_empty(), "{:?}", leftovers(&blocked));
}

#[test]
fn bad_input_is_named_and_exits_2() {
    let d = scratch("bad");
    for (args, needle) in [
        (vec!["--shard", "3/2"], "--shard"),
        (vec!["--shard", "0/0"], "--shard"),
        (vec!["--shard", "two"], "--shard"),
        (vec!["--samples", "0"], "--samples"),
        (vec!["--thickness-mm", "-1"], "--thickness-mm"),
        (vec!["--youngs-gpa", "0"], "--youngs-gpa"),
        (vec!["--poisson", "0.7"], "--poisson"),
        (vec!["--fibers", "1"], "--fibers"),
        (vec!["--config", "/nonexistent/x.toml"], "x.toml"),
    ] {
        let out = d.join("o");
        let mut a = args.clone();
        a.extend(["--out", s(&out)]);
        let (code, stdout, e) = datagen(&a);
        assert_eq!(code, 2, "{args:?}: {e}");
        assert!(e.contains(needle), "{args:?}: {e}");
        assert!(stdout.is_empty());
        assert!(!out.join(CSV_FILE).exists(), "{args:?} wrote nothing");
    }
    // An output folder that cannot be created (a file in the way).
    std::fs::write(d.join("file"), b"x").unwrap();
    let (code, _, e) = datagen(&["--out", s(&d.join("file").join("sub"))]);
    assert_eq!(code, 2);
    assert!(e.contains("output folder"), "{e}");
}

#[test]
fn check_and_merge_name_the_line_of_a_corrupted_csv() {
    let d = scratch("corrupt");
    let out = d.join("o");
    assert_eq!(datagen(&["--out", s(&out), "--samples", "20", "-q"]).0, 0);
    let csv = std::fs::read_to_string(out.join(CSV_FILE)).unwrap();
    let mut lines: Vec<String> = csv.lines().map(String::from).collect();
    let cases = [
        (4usize, "0,3,abc,0.1,0.2", "line 4"),
        (6, "1,0,0,NaN,0.1", "not finite"),
        (3, "0,1,0.1,0.2", "expected 5 fields"),
    ];
    for (line, text, needle) in cases {
        let saved = lines[line - 1].clone();
        lines[line - 1] = text.into();
        std::fs::write(out.join(CSV_FILE), lines.join("\n") + "\n").unwrap();
        let (code, _, e) = datagen(&["check", s(&out)]);
        assert_eq!(code, 2, "{e}");
        let needle = if needle.starts_with("line") {
            format!("triplets.csv:{line}:")
        } else {
            needle.to_string()
        };
        assert!(e.contains(&needle), "{e}");
        assert!(e.contains(&format!(":{line}:")), "names line {line}: {e}");
        let (code, _, e) = datagen(&["merge", s(&out), "--out", s(&d.join("m"))]);
        assert_eq!(code, 2, "{e}");
        assert!(
            e.contains(&format!("triplets.csv:{line}:")),
            "merge names line {line}: {e}"
        );
        lines[line - 1] = saved;
    }
    // A valid CSV edited by hand (a digit appended to the first row: the same values, other
    // bytes): the checksum catches it.
    let mut edited: Vec<String> = csv.lines().map(String::from).collect();
    edited[1].push('0');
    std::fs::write(out.join(CSV_FILE), edited.join("\n") + "\n").unwrap();
    let (code, _, e) = datagen(&["check", s(&out)]);
    assert_eq!(code, 2);
    assert!(e.contains("SHA-256"), "{e}");
    // Out-of-order rows.
    let mut l2: Vec<&str> = csv.lines().collect();
    l2.swap(1, 2);
    std::fs::write(out.join(CSV_FILE), l2.join("\n") + "\n").unwrap();
    let (code, _, e) = datagen(&["check", s(&out)]);
    assert_eq!(code, 2);
    assert!(e.contains("triplets.csv:2:"), "{e}");
}

#[test]
fn a_physically_impossible_row_is_refused_with_its_line() {
    // Sequence 0 of a generated dataset, one row hand-edited past its loaded angle: the
    // format is fine, the physics is not (datagen's datasets come from the FE plant, which
    // never releases there).
    let csv = "seq,step,x_k_rad,u_k_rad,x_next_rad\n\
               0,0,0,0.3,0.25\n\
               0,1,0.25,0.1,0.36\n";
    let err = dataset::parse_csv(std::path::Path::new("t.csv"), csv.as_bytes()).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("t.csv") && msg.contains(":3"),
        "names file and line: {msg}"
    );
    assert!(msg.contains("released-angle-range"), "{msg}");
    // A reverse bend is mirrored: it may not release beyond its start either.
    let csv = "seq,step,x_k_rad,u_k_rad,x_next_rad\n\
               0,0,0,0.3,0.25\n\
               0,1,0.25,-0.1,0.26\n";
    assert!(dataset::parse_csv(std::path::Path::new("t.csv"), csv.as_bytes()).is_err());
    // Within the bound it passes; the same rows as data from elsewhere pass the format checks.
    let ok = "seq,step,x_k_rad,u_k_rad,x_next_rad\n\
              0,0,0,0.3,0.25\n\
              0,1,0.25,-0.1,0.2\n";
    assert!(dataset::parse_csv(std::path::Path::new("t.csv"), ok.as_bytes()).is_ok());
}

#[test]
fn a_row_beyond_the_plans_loaded_angle_cap_is_refused_with_its_line() {
    // A consistent dataset (checksum and sequence structure intact) whose last row of the first
    // sequence was bent past the plan's max_loaded_deg: no datagen run can have made it.
    let d = scratch("cap");
    let out = d.join("o");
    assert_eq!(datagen(&["--out", s(&out), "--samples", "20", "-q"]).0, 0);
    let csv = std::fs::read_to_string(out.join(CSV_FILE)).unwrap();
    let mut lines: Vec<String> = csv.lines().map(String::from).collect();
    // The last row of sequence 0 (its x_next feeds no later row).
    let last = (1..lines.len())
        .rev()
        .find(|&i| lines[i].starts_with("0,"))
        .unwrap();
    let f: Vec<String> = lines[last].split(',').map(String::from).collect();
    let x_k: f64 = f[2].parse().unwrap();
    let cap = 35f64.to_radians();
    let meta_path = out.join(META_FILE);
    let mut meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&meta_path).unwrap()).unwrap();
    // The row bent to `loaded` (released 0.002 rad short of it), the checksum updated: what
    // `datagen check` says.
    let mut check_at = |loaded: f64| {
        let u = loaded - x_k;
        lines[last] = format!("{},{},{x_k},{u},{}", f[0], f[1], loaded - 0.002);
        let text = lines.join("\n") + "\n";
        std::fs::write(out.join(CSV_FILE), &text).unwrap();
        meta["csv_sha256"] = dataset::sha256_hex(text.as_bytes()).into();
        std::fs::write(&meta_path, serde_json::to_string_pretty(&meta).unwrap()).unwrap();
        let (code, _, e) = datagen(&["check", s(&out)]);
        (code, e)
    };
    let (code, e) = check_at(cap + 0.01);
    assert_eq!(code, 2, "{e}");
    assert!(e.contains("loaded-angle-cap"), "{e}");
    assert!(
        e.contains(&format!("triplets.csv:{}:", last + 1)),
        "names the line: {e}"
    );
    // At the cap itself it passes.
    let (code, e) = check_at(cap);
    assert_eq!(code, 0, "{e}");
}

#[test]
fn the_history_column_is_optional_replays_each_sequence_and_is_checked() {
    let d = scratch("history");
    let (plain, hist) = (d.join("plain"), d.join("hist"));
    let args = ["--samples", "40", "--threads", "2", "-q"];
    let (code, _, stderr) = datagen(&[&["--out", s(&plain)][..], &args].concat());
    assert_eq!(code, 0, "{stderr}");
    let (code, _, stderr) =
        datagen(&[&["--out", s(&hist), "--history-column"][..], &args].concat());
    assert_eq!(code, 0, "{stderr}");
    let text = std::fs::read_to_string(hist.join(CSV_FILE)).unwrap();
    assert!(text.starts_with(&format!("{}\n", dataset::CSV_HEADER_HISTORY)));
    let meta = std::fs::read_to_string(hist.join(META_FILE)).unwrap();
    assert!(meta.contains("\"history_column\": true"), "{meta}");
    // The default file and its metadata do not mention it.
    let plain_meta = std::fs::read_to_string(plain.join(META_FILE)).unwrap();
    assert!(!plain_meta.contains("history_column"), "{plain_meta}");
    let a = dataset::load(&plain).unwrap().rows;
    let b = dataset::load(&hist).unwrap().rows;
    assert_eq!(a.len(), b.len());
    // The same bends, and the history an independent replay gives: 0 at every sequence's
    // start, then the largest loaded angle so far.
    let mut h = 0.0f64;
    let mut grew = 0;
    for (p, q) in a.iter().zip(&b) {
        assert_eq!(
            (p.seq, p.step, p.x_k, p.u_k, p.x_next),
            (q.seq, q.step, q.x_k, q.u_k, q.x_next)
        );
        assert_eq!(p.loaded_max, None);
        if q.step == 0 {
            h = 0.0;
        }
        assert_eq!(q.loaded_max, Some(h), "seq {} step {}", q.seq, q.step);
        if q.step > 0 && q.loaded_max > Some(q.x_k + 1e-9) {
            grew += 1;
        }
        h = h.max(q.x_k + q.u_k);
    }
    assert!(
        grew > 5,
        "the history differs from the released angle on re-bends: {grew}"
    );
    let (code, stdout, stderr) = datagen(&["check", s(&hist)]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("rows 40 in"), "{stdout}");

    // A history that disagrees with its sequence is refused with its line.
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let mut f: Vec<String> = lines[3].split(',').map(str::to_string).collect();
    f[5] = "0.5".into();
    lines[3] = f.join(",");
    let bad = lines.join("\n") + "\n";
    let e = dataset::parse_csv(Path::new("t.csv"), bad.as_bytes())
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("t.csv:4:") && e.contains("loaded_max_k_rad"),
        "{e}"
    );
    // Read as data from elsewhere, only the format is held.
    let rows = dataset::parse_csv_with(Path::new("t.csv"), bad.as_bytes(), dataset::Checks::Format)
        .unwrap();
    assert_eq!(rows[2].loaded_max, Some(0.5));
    // A row short of the header's six fields, and a non-finite history, are named.
    let short = format!("{}\n0,0,0,0.1,0.05\n", dataset::CSV_HEADER_HISTORY);
    let e = dataset::parse_csv(Path::new("t.csv"), short.as_bytes())
        .unwrap_err()
        .to_string();
    assert!(e.contains("expected 6 fields"), "{e}");
    let nan = format!("{}\n0,0,0,0.1,0.05,NaN\n", dataset::CSV_HEADER_HISTORY);
    let e = dataset::parse_csv_with(Path::new("t.csv"), nan.as_bytes(), dataset::Checks::Format)
        .unwrap_err()
        .to_string();
    assert!(e.contains("loaded_max_k_rad is not finite"), "{e}");
    // The two files round-trip through the writer byte for byte.
    assert_eq!(
        dataset::csv_bytes(&b),
        std::fs::read(hist.join(CSV_FILE)).unwrap()
    );
    assert_eq!(
        dataset::csv_bytes(&a),
        std::fs::read(plain.join(CSV_FILE)).unwrap()
    );
}
