//! The status page at `/`: server-rendered HTML with the sessions' data embedded as JSON and
//! a small script (no build step) that plots each webbing's measured angle after every bend
//! against its target band; it reloads itself every 10 s.
//!
//! The page shows every session's angles, so it is behind the service's token: a request
//! with the bearer token, or a browser that signed in once at the page's token prompt
//! ([`login_page`], `POST /login`), which sets the read-only cookie [`COOKIE`] (an HttpOnly,
//! SameSite=Strict cookie whose value is [`cookie_value`], a hash of the token: it opens this
//! page and nothing else). `cell serve --public-status` serves it without the token, on a
//! loopback address only.
//!
//! Every plotted point is an SVG `circle` with `class="point"` and `data-session`, `data-k`
//! (the measurement's index, 0 before any bend) and `data-angle` (degrees, as journaled), so
//! a test or a tool reads the plot back from the DOM.

use crate::journal::SessionRecord;

/// The status page's cookie name.
pub const COOKIE: &str = "cell_status";

/// The status cookie's value for `token`: the hex SHA-256 of a fixed domain-separation
/// prefix and the token, so the cookie reveals nothing of the token and is no bearer token.
pub fn cookie_value(token: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    h.update(b"springback-mpc cell status page v1\0");
    h.update(token);
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// The token prompt shown instead of the page to a request without the token (no session
/// data in it); `wrong` adds that the last token given was not the service's.
pub fn login_page(wrong: bool) -> String {
    let note = if wrong {
        "<p class=\"error\">That is not the service's token.</p>"
    } else {
        ""
    };
    format!(
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>springback-mpc cell: sign in</title></head>\
         <body><h1>springback-mpc cell</h1><p>The status page shows the sessions' angles: give the \
         service's token (the file <code>cell serve --token-file</code> names).</p>{note}\
         <form method=\"post\" action=\"/login\"><input type=\"password\" name=\"token\" \
         autocomplete=\"current-password\" required> <button type=\"submit\">Sign in</button></form>\
         </body></html>"
    )
}

/// Finished sessions the page shows besides the open ones.
pub const RECENT_FINISHED: usize = 10;

/// Escapes text for HTML.
fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

const SCRIPT: &str = r#"
const data = JSON.parse(document.getElementById('sessions').textContent);
const NS = 'http://www.w3.org/2000/svg';
const plots = document.getElementById('plots');
for (const s of data) {
  const w = 360, h = 200, pad = 36;
  const lo = s.target_deg - s.tolerance_deg, hi = s.target_deg + s.tolerance_deg;
  const ys = s.angles_deg.concat([lo, hi, 0]);
  const ymin = Math.min(...ys) - 1, ymax = Math.max(...ys) + 1;
  const n = Math.max(s.max_bends, s.angles_deg.length - 1, 1);
  const X = k => pad + (w - 2 * pad) * k / n;
  const Y = v => h - pad - (h - 2 * pad) * (v - ymin) / (ymax - ymin);
  const svg = document.createElementNS(NS, 'svg');
  svg.setAttribute('width', w); svg.setAttribute('height', h);
  svg.setAttribute('data-session', s.id);
  const el = (name, attrs) => {
    const e = document.createElementNS(NS, name);
    for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
    svg.appendChild(e); return e;
  };
  el('rect', {x: pad, y: Y(hi), width: w - 2 * pad, height: Math.max(1, Y(lo) - Y(hi)),
              fill: '#cfe8cf', class: 'band'});
  el('line', {x1: pad, y1: Y(s.target_deg), x2: w - pad, y2: Y(s.target_deg), stroke: '#3a3'});
  let path = '';
  s.angles_deg.forEach((a, k) => { path += (k ? 'L' : 'M') + X(k) + ',' + Y(a); });
  if (path) el('path', {d: path, fill: 'none', stroke: '#36c'});
  s.angles_deg.forEach((a, k) => {
    el('circle', {cx: X(k), cy: Y(a), r: 4, fill: '#36c', class: 'point',
                  'data-session': s.id, 'data-k': k, 'data-angle': a});
  });
  const t = el('text', {x: pad, y: 16, 'font-size': 12});
  t.textContent = s.id + ' (' + s.controller + '): target ' + s.target_deg + ' +- ' +
                  s.tolerance_deg + ' deg, ' + (s.done ? 'done' : 'open');
  for (let k = 0; k <= n; k++) {
    const l = el('text', {x: X(k) - 3, y: h - pad + 14, 'font-size': 10}); l.textContent = k;
  }
  [ymin, s.target_deg, ymax].forEach(v => {
    const l = el('text', {x: 2, y: Y(v) + 3, 'font-size': 10}); l.textContent = v.toFixed(1);
  });
  plots.appendChild(svg);
}
document.body.setAttribute('data-ready', '1');
"#;

/// The page for these sessions.
pub fn page(sessions: &[SessionRecord]) -> String {
    let data: Vec<serde_json::Value> = sessions
        .iter()
        .map(|r| {
            serde_json::json!({
                "id": r.id,
                "controller": r.spec.controller,
                "target_deg": r.spec.target_deg,
                "tolerance_deg": r.spec.tolerance_deg,
                "max_bends": r.spec.max_bends,
                "done": r.done(),
                "angles_deg": r.history.iter().map(|e| e.angle_deg).collect::<Vec<_>>(),
            })
        })
        .collect();
    // `</` may not appear inside a script element.
    let json = serde_json::to_string(&data)
        .unwrap_or_else(|_| "[]".into())
        .replace("</", "<\\/");
    let open = sessions.iter().filter(|r| !r.done()).count();
    let mut rows = String::new();
    for r in sessions {
        let last = r.history.last();
        rows += &format!(
            "<tr><td>{}</td><td>{}</td><td>{} &plusmn; {}</td><td>{}</td><td>{}</td><td>{}</td></tr>\n",
            esc(&r.id),
            esc(&r.spec.controller),
            r.spec.target_deg,
            r.spec.tolerance_deg,
            r.history.iter().filter(|e| e.decision.u_deg != 0.0).count(),
            last.map_or("-".into(), |e| format!("{:.3}", e.angle_deg)),
            if r.done() {
                last.and_then(|e| e.decision.reason)
                    .map_or_else(|| "done".into(), |r| r.name().to_string())
            } else {
                "open".into()
            }
        );
    }
    format!(
        r#"<!doctype html>
<html lang="en"><head><meta charset="utf-8"><meta http-equiv="refresh" content="10">
<title>springback-mpc cell</title>
<style>body{{font-family:sans-serif;margin:1.5em}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:2px 8px}}svg{{margin:6px;border:1px solid #eee}}</style>
</head><body>
<h1>springback-mpc cell</h1>
<p>{open} open session{s}; the {RECENT_FINISHED} most recent finished ones below them. Measured angle after every bend against the target band.</p>
<table><tr><th>session</th><th>controller</th><th>target [deg]</th><th>bends</th><th>last measured [deg]</th><th>state</th></tr>
{rows}</table>
<div id="plots"></div>
<script id="sessions" type="application/json">{json}</script>
<script>{SCRIPT}</script>
</body></html>
"#,
        s = if open == 1 { "" } else { "s" },
    )
}
