//! The journal: every session and every measurement with its reply, in SQLite (WAL,
//! `synchronous = FULL`: a reply leaves only after its row is on disk).
//!
//! Tables: `sessions(seq, id, created_ms, spec)`, and `measurements(session, k, request_id,
//! request, reply, ts_ms)` with `(session, k)` and `(session, request_id)` unique. `spec`,
//! `request` and `reply` are the JSON bodies as the service read and wrote them. Writes
//! begin `IMMEDIATE` (they take the write lock first, so a writer waits for another instead
//! of failing on a snapshot that went stale between its read and its write).

use std::path::Path;

use rusqlite::{params, Connection, OptionalExtension, TransactionBehavior};

use crate::api::SessionSpec;
pub use crate::api::{Entry, SessionRecord};
use crate::CellError;

/// The journal's connection.
pub struct Journal {
    db: Connection,
}

fn sql(e: rusqlite::Error) -> CellError {
    CellError::Journal(e.to_string())
}

/// Milliseconds since the Unix epoch.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_millis()).unwrap_or(i64::MAX))
}

impl Journal {
    /// Opens (or creates) the journal at `path`.
    pub fn open(path: &Path) -> Result<Self, CellError> {
        let db = Connection::open(path)
            .map_err(|e| CellError::Journal(format!("{}: {e}", path.display())))?;
        db.pragma_update(None, "journal_mode", "WAL").map_err(sql)?;
        db.pragma_update(None, "synchronous", "FULL").map_err(sql)?;
        db.busy_timeout(std::time::Duration::from_secs(5))
            .map_err(sql)?;
        db.execute_batch(
            "CREATE TABLE IF NOT EXISTS sessions (
                 seq INTEGER PRIMARY KEY AUTOINCREMENT,
                 id TEXT NOT NULL UNIQUE,
                 created_ms INTEGER NOT NULL,
                 spec TEXT NOT NULL,
                 request_id TEXT UNIQUE);
             CREATE TABLE IF NOT EXISTS measurements (
                 session TEXT NOT NULL REFERENCES sessions(id),
                 k INTEGER NOT NULL,
                 request_id TEXT NOT NULL,
                 request TEXT NOT NULL,
                 reply TEXT NOT NULL,
                 ts_ms INTEGER NOT NULL,
                 PRIMARY KEY (session, k),
                 UNIQUE (session, request_id));",
        )
        .map_err(sql)?;
        Ok(Self { db })
    }

    /// The session `id` with its history, if it exists.
    pub fn session(&self, id: &str) -> Result<Option<SessionRecord>, CellError> {
        session_on(&self.db, id)
    }

    /// The stored request and reply of `request_id` in session `id`, if any.
    pub fn find_request(
        &self,
        id: &str,
        request_id: &str,
    ) -> Result<Option<(String, String)>, CellError> {
        self.db
            .prepare_cached(
                "SELECT request, reply FROM measurements WHERE session = ?1 AND request_id = ?2",
            )
            .map_err(sql)?
            .query_row([id, request_id], |r| Ok((r.get(0)?, r.get(1)?)))
            .optional()
            .map_err(sql)
    }

    /// The sessions the status page shows: every open one (no finishing decision yet) and
    /// the `finished` most recent finished ones, in creation order.
    pub fn status_ids(&self, finished: usize) -> Result<Vec<String>, CellError> {
        let mut st = self
            .db
            .prepare(
                "SELECT id FROM (
                     SELECT seq, id FROM sessions WHERE id NOT IN (
                         SELECT session FROM measurements WHERE reply LIKE '%\"done\":true%')
                     UNION
                     SELECT seq, id FROM (SELECT seq, id FROM sessions WHERE id IN (
                         SELECT session FROM measurements WHERE reply LIKE '%\"done\":true%')
                         ORDER BY seq DESC LIMIT ?1))
                 ORDER BY seq",
            )
            .map_err(sql)?;
        let rows = st
            .query_map([i64::try_from(finished).unwrap_or(i64::MAX)], |r| {
                r.get::<_, String>(0)
            })
            .map_err(sql)?;
        rows.collect::<Result<Vec<_>, _>>().map_err(sql)
    }

    /// Journals a batch of measurements and session creations in one transaction (one
    /// `fsync`: group commit), in order. Each measurement is first checked as [`Writer`]
    /// documents; a creation is [`Writer::create`]'s, whose refusal (a request id with
    /// another body) is that item's outcome alone. The outcomes come back in order.
    pub fn write_batch(&mut self, batch: &[Work]) -> Result<Vec<Written>, CellError> {
        self.write_batch_failing(batch, None)
    }

    /// [`Journal::write_batch`], failing (for the fault-injection tests) after `fail_after`
    /// items when given: the transaction is dropped uncommitted and nothing of the batch
    /// remains.
    fn write_batch_failing(
        &mut self,
        batch: &[Work],
        fail_after: Option<usize>,
    ) -> Result<Vec<Written>, CellError> {
        let ts = now_ms();
        let tx = self
            .db
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(sql)?;
        let mut out = Vec::with_capacity(batch.len());
        let failed = |written: usize| {
            CellError::Journal(format!(
                "fault injection ({FAULT_FAIL_BATCH}): the group commit failed after {written} \
                 of its {} items",
                batch.len()
            ))
        };
        for w in batch {
            if fail_after == Some(out.len()) {
                return Err(failed(out.len()));
            }
            out.push(match w {
                Work::Append(a) => Written::Appended(append_in(&tx, a, ts)?),
                Work::Create(spec) => Written::Created(match create_in(&tx, spec) {
                    Err(e @ CellError::Conflict(_)) => Err(e),
                    other => {
                        let (r, new) = other?;
                        Ok((Box::new(r), new))
                    }
                }),
            });
        }
        // A batch shorter than the fault's count fails after its last item, still uncommitted.
        if fail_after.is_some() {
            return Err(failed(out.len()));
        }
        tx.commit().map_err(sql)?;
        Ok(out)
    }

    /// Session ids after `after` (exclusive), in creation order, at most `limit`.
    pub fn list(&self, after: Option<&str>, limit: usize) -> Result<Vec<String>, CellError> {
        let after_seq: i64 = match after {
            Some(a) => self
                .db
                .query_row("SELECT seq FROM sessions WHERE id = ?1", [a], |r| r.get(0))
                .optional()
                .map_err(sql)?
                .ok_or_else(|| CellError::Field {
                    field: "after",
                    what: format!("no session '{a}'"),
                })?,
            None => 0,
        };
        let mut st = self
            .db
            .prepare("SELECT id FROM sessions WHERE seq > ?1 ORDER BY seq LIMIT ?2")
            .map_err(sql)?;
        let rows = st
            .query_map(
                params![after_seq, i64::try_from(limit).unwrap_or(i64::MAX)],
                |r| r.get::<_, String>(0),
            )
            .map_err(sql)?;
        rows.collect::<Result<Vec<_>, _>>().map_err(sql)
    }
}

/// The session `id` with its history, if it exists, read on `db` (a connection or an open
/// transaction).
fn session_on(db: &Connection, id: &str) -> Result<Option<SessionRecord>, CellError> {
    let row = db
        .prepare_cached("SELECT created_ms, spec FROM sessions WHERE id = ?1")
        .map_err(sql)?
        .query_row([id], |r| Ok((r.get::<_, i64>(0)?, r.get::<_, String>(1)?)))
        .optional()
        .map_err(sql)?;
    let Some((created_ms, spec)) = row else {
        return Ok(None);
    };
    let spec: SessionSpec = serde_json::from_str(&spec)
        .map_err(|e| CellError::Journal(format!("session {id}: stored spec: {e}")))?;
    let mut st = db
        .prepare_cached(
            "SELECT k, request_id, request, reply, ts_ms FROM measurements
             WHERE session = ?1 ORDER BY k",
        )
        .map_err(sql)?;
    let rows = st
        .query_map([id], |r| {
            Ok((
                r.get::<_, i64>(0)?,
                r.get::<_, String>(1)?,
                r.get::<_, String>(2)?,
                r.get::<_, String>(3)?,
                r.get::<_, i64>(4)?,
            ))
        })
        .map_err(sql)?;
    let mut history = Vec::new();
    for row in rows {
        let (k, request_id, request, reply, ts_ms) = row.map_err(sql)?;
        let bad =
            |e: serde_json::Error| CellError::Journal(format!("session {id} measurement {k}: {e}"));
        let req: crate::api::MeasurementRequest = serde_json::from_str(&request).map_err(bad)?;
        history.push(Entry {
            k: usize::try_from(k).unwrap_or(0),
            request_id,
            angle_deg: req.angle_deg,
            decision: serde_json::from_str(&reply).map_err(bad)?,
            ts_ms,
        });
    }
    Ok(Some(SessionRecord {
        id: id.to_string(),
        created_ms,
        chance: spec.chance_in_force(),
        spec,
        history,
    }))
}

/// Creates a session inside the open transaction `db`: its id is `s` and its sequence
/// number, zero-padded. A spec with a `request_id` already journaled returns that session
/// (`(record, false)`) when the spec is the same, and [`CellError::Conflict`] when it is not.
fn create_in(db: &Connection, spec: &SessionSpec) -> Result<(SessionRecord, bool), CellError> {
    let text = serde_json::to_string(spec).map_err(|e| CellError::Internal(e.to_string()))?;
    if let Some(r) = &spec.request_id {
        let found: Option<(String, String)> = db
            .query_row(
                "SELECT id, spec FROM sessions WHERE request_id = ?1",
                [r],
                |row| Ok((row.get(0)?, row.get(1)?)),
            )
            .optional()
            .map_err(sql)?;
        if let Some((id, stored)) = found {
            if stored != text {
                return Err(CellError::Conflict(format!(
                    "request_id '{r}' created session {id} with another body: {stored}"
                )));
            }
            let rec = session_on(db, &id)?
                .ok_or_else(|| CellError::Journal(format!("session {id} vanished")))?;
            return Ok((rec, false));
        }
    }
    let created_ms = now_ms();
    let seq: i64 = db
        .query_row("SELECT COALESCE(MAX(seq), 0) + 1 FROM sessions", [], |r| {
            r.get(0)
        })
        .map_err(sql)?;
    let id = format!("s{seq:06}");
    db.execute(
        "INSERT INTO sessions (seq, id, created_ms, spec, request_id) VALUES (?1, ?2, ?3, ?4, ?5)",
        params![seq, id, created_ms, text, spec.request_id],
    )
    .map_err(sql)?;
    Ok((
        SessionRecord {
            id,
            created_ms,
            chance: spec.chance_in_force(),
            spec: spec.clone(),
            history: Vec::new(),
        },
        true,
    ))
}

/// Journals `a` inside the open transaction `db` at time `ts_ms`, unless its request id or its
/// measurement number is already there.
fn append_in(db: &Connection, a: &Append, ts_ms: i64) -> Result<Appended, CellError> {
    let stored: Option<(String, String)> = db
        .prepare_cached(
            "SELECT request, reply FROM measurements WHERE session = ?1 AND request_id = ?2",
        )
        .map_err(sql)?
        .query_row([&a.session, &a.request_id], |r| Ok((r.get(0)?, r.get(1)?)))
        .optional()
        .map_err(sql)?;
    if let Some((request, reply)) = stored {
        return Ok(Appended::Retried { request, reply });
    }
    let n: i64 = db
        .prepare_cached("SELECT COUNT(*) FROM measurements WHERE session = ?1")
        .map_err(sql)?
        .query_row([&a.session], |r| r.get(0))
        .map_err(sql)?;
    if usize::try_from(n).unwrap_or(usize::MAX) != a.k {
        return Ok(Appended::Raced);
    }
    db.prepare_cached(
        "INSERT INTO measurements (session, k, request_id, request, reply, ts_ms)
         VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
    )
    .map_err(sql)?
    .execute(params![
        a.session,
        i64::try_from(a.k).unwrap_or(i64::MAX),
        a.request_id,
        a.request,
        a.reply,
        ts_ms
    ])
    .map_err(sql)?;
    Ok(Appended::Done)
}

/// What the [`Writer`] journals.
#[derive(Debug, Clone)]
pub enum Work {
    /// A measurement with its reply.
    Append(Append),
    /// A new session.
    Create(SessionSpec),
}

/// What became of a [`Work`].
#[derive(Debug)]
pub enum Written {
    /// The measurement's outcome.
    Appended(Appended),
    /// The session created (`true`) or found under its request id (`false`), or the refusal
    /// of a request id journaled with another spec.
    Created(Result<(Box<SessionRecord>, bool), CellError>),
}

/// A measurement to journal.
#[derive(Debug, Clone)]
pub struct Append {
    /// Session id.
    pub session: String,
    /// Its index: the measurements journaled before it.
    pub k: usize,
    /// The client's request id.
    pub request_id: String,
    /// The request body as journaled.
    pub request: String,
    /// The reply.
    pub reply: String,
}

/// What became of an [`Append`].
#[derive(Debug, Clone, PartialEq)]
pub enum Appended {
    /// Journaled (and on disk once the call returns).
    Done,
    /// The request id was already journaled (a retry that raced the first): its stored
    /// request and reply.
    Retried {
        /// The stored request body.
        request: String,
        /// The stored reply.
        reply: String,
    },
    /// Another measurement of the session was journaled first.
    Raced,
}

type Job = (Work, std::sync::mpsc::SyncSender<Result<Written, String>>);

/// The journal's writer: one thread with its own connection that commits whatever
/// measurements and session creations are waiting in one transaction, so concurrent sessions
/// share an `fsync` (group commit) and no reply leaves before its row is on disk.
pub struct Writer {
    tx: std::sync::mpsc::Sender<Job>,
}

/// Fault injection for the tests: with `CELL_FAULT_FAIL_BATCH=N` in the environment the
/// writer's `N`-th group commit fails part-way, after its first item is written and before
/// the commit, so the transaction rolls back and every request waiting on it gets the error.
pub const FAULT_FAIL_BATCH: &str = "CELL_FAULT_FAIL_BATCH";

/// Most items one group commit takes.
pub const MAX_BATCH: usize = 256;

impl Writer {
    /// Starts the writer on the journal at `path`.
    pub fn start(path: &Path) -> Result<Self, CellError> {
        let mut j = Journal::open(path)?;
        let (tx, rx) = std::sync::mpsc::channel::<Job>();
        let fail_at = std::env::var(FAULT_FAIL_BATCH)
            .ok()
            .and_then(|v| v.parse::<usize>().ok());
        let mut batches = 0usize;
        std::thread::Builder::new()
            .name("cell-journal-writer".into())
            .spawn(move || {
                while let Ok(first) = rx.recv() {
                    let mut jobs = vec![first];
                    while jobs.len() < MAX_BATCH {
                        match rx.try_recv() {
                            Ok(j) => jobs.push(j),
                            Err(_) => break,
                        }
                    }
                    let (work, replies): (Vec<Work>, Vec<_>) = jobs.into_iter().unzip();
                    batches += 1;
                    let fail = (fail_at == Some(batches)).then_some(1);
                    match j.write_batch_failing(&work, fail) {
                        Ok(out) => {
                            for (reply, o) in replies.into_iter().zip(out) {
                                let _ = reply.send(Ok(o));
                            }
                        }
                        Err(e) => {
                            for reply in replies {
                                let _ = reply.send(Err(e.to_string()));
                            }
                        }
                    }
                }
            })
            .map_err(|e| CellError::Io(format!("journal writer: {e}")))?;
        Ok(Self { tx })
    }

    fn write(&self, w: Work) -> Result<Written, CellError> {
        let (tx, rx) = std::sync::mpsc::sync_channel(1);
        self.tx
            .send((w, tx))
            .map_err(|_| CellError::Journal("the writer has stopped".into()))?;
        rx.recv()
            .map_err(|_| CellError::Journal("the writer has stopped".into()))?
            .map_err(CellError::Journal)
    }

    /// Journals `a`; returns once it is on disk (or known to be a retry or a race).
    pub fn append(&self, a: Append) -> Result<Appended, CellError> {
        match self.write(Work::Append(a))? {
            Written::Appended(o) => Ok(o),
            Written::Created(_) => {
                Err(CellError::Internal("the writer answered a creation".into()))
            }
        }
    }

    /// Creates a session (id `s` and its zero-padded sequence number); a spec whose
    /// `request_id` is already journaled returns that session (`(record, false)`) when the
    /// spec is the same, and [`CellError::Conflict`] when it is not. Returns once it is on
    /// disk.
    pub fn create(&self, spec: SessionSpec) -> Result<(SessionRecord, bool), CellError> {
        match self.write(Work::Create(spec))? {
            Written::Created(o) => o.map(|(r, new)| (*r, new)),
            Written::Appended(_) => Err(CellError::Internal(
                "the writer answered a measurement".into(),
            )),
        }
    }
}
