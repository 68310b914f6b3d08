//! The status page in a real headless browser (Debian's `chromium`): loaded while a session
//! runs, its plotted points read back from the DOM equal the journal's measured angles.
//!
//! `scripts/test` installs chromium; elsewhere install it (`apt-get install chromium`) or point
//! `CELL_CHROMIUM` at another Chromium. A missing browser fails the test; it never skips.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use cell::drive::Client;

const TOKEN: &str = "status-token-0123456789abcdef";

fn chromium() -> String {
    let bin = std::env::var("CELL_CHROMIUM").unwrap_or_else(|_| "chromium".into());
    let found = Command::new(&bin)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    assert!(
        found,
        "no `{bin}`: install Debian's chromium (apt-get install chromium), set CELL_CHROMIUM, or run scripts/test, which installs it"
    );
    bin
}

/// The DOM after the page's script ran.
fn dom(bin: &str, url: &str) -> String {
    let out = Command::new(bin)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--virtual-time-budget=2000",
            "--dump-dom",
            url,
        ])
        .stderr(Stdio::null())
        .output()
        .unwrap();
    assert!(out.status.success(), "{bin} failed");
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The plotted points of `session`: (k, angle).
fn points(dom: &str, session: &str) -> Vec<(usize, f64)> {
    let attr = |tag: &str, name: &str| -> Option<String> {
        let key = format!("{name}=\"");
        let i = tag.find(&key)? + key.len();
        Some(tag[i..].split('"').next()?.to_string())
    };
    dom.split("<circle")
        .skip(1)
        .map(|t| t.split('>').next().unwrap_or(""))
        .filter(|t| attr(t, "class").as_deref() == Some("point"))
        .filter(|t| attr(t, "data-session").as_deref() == Some(session))
        .map(|t| {
            (
                attr(t, "data-k").unwrap().parse().unwrap(),
                attr(t, "data-angle").unwrap().parse().unwrap(),
            )
        })
        .collect()
}

#[test]
fn the_status_page_plots_what_the_journal_holds() {
    let bin = chromium();
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("cell-status");
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    let tok = d.join("TOKEN");
    std::fs::write(&tok, TOKEN).unwrap();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&tok, std::fs::Permissions::from_mode(0o600)).unwrap();
    }
    struct Kill(std::process::Child);
    impl Drop for Kill {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
    let mut child = Command::new(env!("CARGO_BIN_EXE_cell"))
        .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
        .args([
            "serve",
            "--addr",
            "127.0.0.1:0",
            "--db",
            d.join("cell.sqlite").to_str().unwrap(),
            "--token-file",
            tok.to_str().unwrap(),
            // The page is behind the token (a browser signs in once); on loopback it may be
            // public, which the headless browser's one-shot DOM dump needs.
            "--public-status",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let child = Kill(child);
    let mut line = String::new();
    let addr = loop {
        line.clear();
        assert!(
            err.read_line(&mut line).unwrap() > 0,
            "cell serve ended early"
        );
        if let Some(a) = line.trim().strip_prefix("cell: listening on ") {
            break a.to_string();
        }
    };
    std::thread::spawn(move || {
        let mut sink = String::new();
        while err.read_line(&mut sink).unwrap_or(0) > 0 {
            sink.clear();
        }
    });
    let url = format!("http://{addr}");
    let c = Client::new(&url, TOKEN, Duration::ZERO);
    let spec = serde_json::json!({"target_deg": 18.0, "controller": "gp-chance-online"});
    let (s, v, _) = c.post("/v1/sessions", &spec).unwrap();
    assert_eq!(s, 201);
    let id = v["id"].as_str().unwrap().to_string();
    let m = format!("/v1/sessions/{id}/measurements");
    let angles = [0.013_f64, 15.271_828_182_845_9];
    let page: PathBuf = PathBuf::from(&url);
    let mut expect = Vec::new();
    for (k, a) in angles.iter().enumerate() {
        let (s, v, _) = c
            .post(
                &m,
                &serde_json::json!({"angle_deg": a, "request_id": format!("r{k}")}),
            )
            .unwrap();
        assert_eq!(s, 200, "{v}");
        assert_eq!(v["done"], false, "the session is still running: {v}");
        expect.push((k, *a));
        // Loaded while the session runs: one point per measurement so far, as journaled.
        let html = dom(&bin, page.to_str().unwrap());
        assert!(html.contains("data-ready=\"1\""), "the script ran");
        assert_eq!(points(&html, &id), expect, "after measurement {k}");
        assert!(html.contains("1 open session"), "{html}");
    }
    drop(child);
}
