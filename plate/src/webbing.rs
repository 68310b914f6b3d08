//! One webbing bent in simulation: the FE plant as the closed loop's plant ([`Webbing`],
//! [`Mirrored`], a memo of a shared first bend [`FirstBend`]), one closed loop of any rule
//! ([`run_closed_loop`], which drives an [`mpc::Session`]), the oracle's search as a rule
//! ([`Oracle`]), the run's record ([`RunRecord`]) and the plant batches a run bends
//! ([`Batch`]). `bench eval` runs a grid of these; the plate planner one per webbing.

use std::fmt;
use std::str::FromStr;

use fe_plant::{AnyPlant, BendingPlant, GripperMode, PlantConfig};
use mpc::select::Band as Limits;
use mpc::{DoneReason, End, Policy, Session};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::PlateError;

/// Targets at or below this angle \[deg\] are inside the training data's range; the ones
/// above are reported apart, as extrapolation (the dataset's loaded angles stop at 35 deg
/// and few released angles pass 30).
pub const INTERPOLATION_LIMIT_DEG: f64 = 30.0;

/// A blind plant batch: how the cell's plant differs from the nominal one the model was
/// trained on, as factors applied together. In flags and files, its name: `nominal`, one
/// factor (`S-10%` yield stress, `t+5%` thickness, `E-5%` Young's modulus, `d+20%` pivot
/// distance, each a signed percentage; `fine-mesh`; `free-gripper`) or several joined by `&`
/// (`S-20%&t+5%`), written in that order; or `random:N`, N plates each drawn from the
/// nominal grade's supply ranges ([`Batch::plants`]), which combines with `d`, `fine-mesh`
/// and `free-gripper` but not with the `S`, `t` and `E` it draws.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct Batch {
    /// Yield stress change \[%\] (`S`).
    pub yield_pct: f64,
    /// Thickness change \[%\] (`t`); the mesh keeps the nominal element count.
    pub thickness_pct: f64,
    /// Young's modulus change \[%\] (`E`).
    pub youngs_pct: f64,
    /// Pivot distance change \[%\] (`d`); pivot gripper only.
    pub pivot_pct: f64,
    /// The mesh refined 4x in elements and fibers (`fine-mesh`).
    pub fine_mesh: bool,
    /// Held by a `free` gripper, a pure end moment (`free-gripper`).
    pub free_gripper: bool,
    /// Plates drawn from the grade's ranges (`random:N`); 0: the one plant of the factors.
    pub random: usize,
}

impl Batch {
    /// The nominal webbing.
    pub const NOMINAL: Batch = Batch {
        yield_pct: 0.0,
        thickness_pct: 0.0,
        youngs_pct: 0.0,
        pivot_pct: 0.0,
        fine_mesh: false,
        free_gripper: false,
        random: 0,
    };
    /// Most plates of a `random:N` batch.
    pub const MAX_RANDOM: usize = 10_000;
    /// The nominal webbing on a mesh refined 4x in elements and fibers.
    pub const FINE_MESH: Batch = Batch {
        fine_mesh: true,
        ..Batch::NOMINAL
    };
    /// The nominal webbing held by a `free` gripper.
    pub const FREE_GRIPPER: Batch = Batch {
        free_gripper: true,
        ..Batch::NOMINAL
    };

    /// Yield stress scaled by `1 + pct/100`.
    pub fn yield_pct(pct: f64) -> Batch {
        Batch {
            yield_pct: pct,
            ..Batch::NOMINAL
        }
    }

    /// Thickness scaled by `1 + pct/100`.
    pub fn thickness_pct(pct: f64) -> Batch {
        Batch {
            thickness_pct: pct,
            ..Batch::NOMINAL
        }
    }

    /// Young's modulus scaled by `1 + pct/100`.
    pub fn youngs_pct(pct: f64) -> Batch {
        Batch {
            youngs_pct: pct,
            ..Batch::NOMINAL
        }
    }

    /// Pivot distance scaled by `1 + pct/100`.
    pub fn pivot_pct(pct: f64) -> Batch {
        Batch {
            pivot_pct: pct,
            ..Batch::NOMINAL
        }
    }

    /// The batches of the default grid, in their order: the nominal plate, yield stress
    /// +-10, 20 and 30 %, thickness +-5 and 10 %, modulus +-5 and 10 %, pivot distance +-20
    /// and 40 %, the fine mesh, the free gripper and 50 random plates of the grade
    /// (`random:50`).
    pub fn all() -> Vec<Batch> {
        let mut v = vec![Batch::NOMINAL];
        for p in [10.0, 20.0, 30.0] {
            v.extend([Batch::yield_pct(-p), Batch::yield_pct(p)]);
        }
        for p in [5.0, 10.0] {
            v.extend([Batch::thickness_pct(-p), Batch::thickness_pct(p)]);
        }
        for p in [5.0, 10.0] {
            v.extend([Batch::youngs_pct(-p), Batch::youngs_pct(p)]);
        }
        for p in [20.0, 40.0] {
            v.extend([Batch::pivot_pct(-p), Batch::pivot_pct(p)]);
        }
        v.extend([Batch::FINE_MESH, Batch::FREE_GRIPPER]);
        v.push(Batch {
            random: 50,
            ..Batch::NOMINAL
        });
        v
    }

    /// The batch's plates: the one plant of [`Batch::apply`], or for `random:N` N plates,
    /// plate `i` of `nominal` with its yield stress `S`, modulus `E` (uniform over the
    /// ranges of `nominal`'s grade, [`fe_plant::Grade::range`]) and thickness (uniform
    /// within [`fe_plant::THICKNESS_TOLERANCE`] of the nominal) drawn from the stream
    /// seeded `seed ^ fnv1a("random|i")`, then the other factors applied. A custom material
    /// has no ranges: an error.
    pub fn plants(&self, nominal: &PlantConfig, seed: u64) -> Result<Vec<PlantConfig>, PlateError> {
        if self.random == 0 {
            return Ok(vec![self.apply(nominal)?]);
        }
        let grade = nominal.grade().ok_or_else(|| {
            PlateError::Input(format!(
                "--batches: '{self}' draws plates from the ranges of the plant's grade, but \
                 the plant's material is custom (no fe_plant::Grade has its constants)"
            ))
        })?;
        let r = grade.range();
        let t = fe_plant::THICKNESS_TOLERANCE;
        let rest = Batch { random: 0, ..*self };
        (0..self.random)
            .map(|i| {
                let mut rng = ChaCha8Rng::seed_from_u64(seed ^ fnv1a(&format!("random|{i}")));
                let mut u = |[a, b]: [f64; 2]| a + (b - a) * rng.random::<f64>();
                let mut c = *nominal;
                c.material.yield_stress = u(r.yield_stress);
                c.material.youngs_modulus = u(r.youngs_modulus);
                c.thickness = nominal.thickness * u([1.0 - t, 1.0 + t]);
                rest.apply(&c)
            })
            .collect()
    }

    /// The cell's plant: `nominal` changed by every factor (yield, thickness, modulus, pivot
    /// distance, mesh, gripper).
    pub fn apply(&self, nominal: &PlantConfig) -> Result<PlantConfig, PlateError> {
        let mut c = *nominal;
        let f = |pct: f64| 1.0 + pct / 100.0;
        c.material.yield_stress *= f(self.yield_pct);
        c.thickness *= f(self.thickness_pct);
        c.material.youngs_modulus *= f(self.youngs_pct);
        if self.pivot_pct != 0.0 {
            match &mut c.gripper {
                GripperMode::Pivot { distance } if !self.free_gripper => *distance *= f(self.pivot_pct),
                _ => {
                    return Err(PlateError::Input(format!(
                        "--batches: '{self}' scales the pivot distance, but the plant's gripper is free"
                    )))
                }
            }
        }
        if self.fine_mesh {
            c.elements = (4 * c.elements).min(fe_plant::config::MAX_ELEMENTS);
            c.fibers *= 4;
        }
        if self.free_gripper {
            c.gripper = GripperMode::Free;
        }
        c.validate()
            .map_err(|e| PlateError::Input(format!("--batches: '{self}': {e}")))?;
        Ok(c)
    }
}

impl fmt::Display for Batch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut parts = Vec::new();
        for (q, p) in [
            ("S", self.yield_pct),
            ("t", self.thickness_pct),
            ("E", self.youngs_pct),
            ("d", self.pivot_pct),
        ] {
            if p != 0.0 {
                parts.push(format!("{q}{p:+}%"));
            }
        }
        if self.fine_mesh {
            parts.push("fine-mesh".into());
        }
        if self.free_gripper {
            parts.push("free-gripper".into());
        }
        if self.random > 0 {
            parts.insert(0, format!("random:{}", self.random));
        }
        if parts.is_empty() {
            f.write_str("nominal")
        } else {
            f.write_str(&parts.join("&"))
        }
    }
}

impl TryFrom<String> for Batch {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
    }
}

impl From<Batch> for String {
    fn from(b: Batch) -> String {
        b.to_string()
    }
}

impl FromStr for Batch {
    type Err = String;
    /// `nominal`, or factors joined by `&`, each at most once.
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "nominal" {
            return Ok(Batch::NOMINAL);
        }
        let bad = |t: &str| {
            format!(
                "unknown batch '{t}' (nominal, fine-mesh, free-gripper, random:N, or S|t|E|d followed by a signed percentage such as S-10%; factors joined by &, e.g. S-20%&t+5%)"
            )
        };
        let mut b = Batch::NOMINAL;
        let mut seen = String::new();
        for tok in s.split('&') {
            let key = match tok {
                "fine-mesh" => {
                    b.fine_mesh = true;
                    'm'
                }
                "free-gripper" => {
                    b.free_gripper = true;
                    'g'
                }
                _ if tok.starts_with("random:") => {
                    let n = &tok["random:".len()..];
                    b.random = match n.parse::<usize>() {
                        Ok(n) if (1..=Batch::MAX_RANDOM).contains(&n) => n,
                        _ => {
                            return Err(format!(
                                "batch '{s}': random:N needs a plate count N in 1..={}, got '{n}'",
                                Batch::MAX_RANDOM
                            ))
                        }
                    };
                    'r'
                }
                _ => {
                    let mut ch = tok.chars();
                    let q = ch.next().ok_or_else(|| bad(tok))?;
                    let num = ch.as_str().strip_suffix('%').ok_or_else(|| bad(tok))?;
                    if !(num.starts_with('+') || num.starts_with('-')) {
                        return Err(bad(tok));
                    }
                    let p: f64 = num.parse().map_err(|_| bad(tok))?;
                    if !(p.is_finite() && p > -100.0) {
                        return Err(format!("batch '{s}': the change must be above -100 %"));
                    }
                    match q {
                        'S' => b.yield_pct = p,
                        't' => b.thickness_pct = p,
                        'E' => b.youngs_pct = p,
                        'd' => b.pivot_pct = p,
                        _ => return Err(bad(tok)),
                    }
                    q
                }
            };
            if seen.contains(key) {
                return Err(format!(
                    "batch '{s}': '{tok}' changes what another factor changes"
                ));
            }
            seen.push(key);
        }
        if b.random > 0 && (b.yield_pct != 0.0 || b.thickness_pct != 0.0 || b.youngs_pct != 0.0) {
            return Err(format!(
                "batch '{s}': random:N draws the yield stress, modulus and thickness; it does \
                 not combine with S, t or E factors"
            ));
        }
        Ok(b)
    }
}

/// One run of one controller, its angles in the plant's frame (signed as the target).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// True angles, start included \[deg\].
    pub states_deg: Vec<f64>,
    /// Measured angles, the first of each state \[deg\].
    pub measured_deg: Vec<f64>,
    /// Measurements taken of each state (more than 1 where the controller asked to measure
    /// again).
    pub measured_counts: Vec<usize>,
    /// How the run ended: a [`mpc::DoneReason`]'s name (`in-band`, `overbent`, ...) or
    /// `plant-failed`.
    pub end: String,
    /// Inputs applied \[deg\].
    pub inputs_deg: Vec<f64>,
    /// The angle the controller expected after each input \[deg\] (NaN when it stated
    /// none: the secant rule's first bend; the oracle's is the searched plant's).
    pub predicted_deg: Vec<f64>,
    /// The true angle was ever beyond `target + tolerance`.
    pub overbent: bool,
    /// The true final angle is within tolerance.
    pub success: bool,
    /// The run stopped on a measurement within tolerance.
    pub measured_converged: bool,
    /// Ended short, the controller refusing to bend or bending without effect.
    pub stalled: bool,
    /// The plant's error, when a bend failed.
    pub plant_failed: Option<String>,
    /// Accumulated permanent rotation `sum_k |x[k+1] - x[k]|` of the run's bends \[deg\].
    pub plastic_rotation_deg: f64,
    /// Plastic work the run's bends dissipated in the webbing \[mJ\] (pre-bends excluded).
    pub plastic_work_mj: f64,
    /// Total solve time of the controller \[s\].
    pub solve_s: f64,
    /// Decisions taken.
    pub decisions: usize,
    /// Measurements the controller asked for beyond the one after each bend (`measure`
    /// decisions of the stopping test, [`mpc::confirm`]).
    pub measurements: usize,
}

impl RunRecord {
    /// Bends applied.
    pub fn bends(&self) -> usize {
        self.inputs_deg.len()
    }
}

/// A stable 64-bit FNV-1a hash: the noise stream of a run is keyed by its condition's name.
pub fn fnv1a(s: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in s.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// What a closed loop bends: a webbing's plant, or the same seen mirrored ([`Mirrored`]).
pub trait Webbing: Clone {
    /// The released angle now \[rad\].
    fn angle(&self) -> f64;
    /// Bends by `u` \[rad\] and returns the released angle.
    fn bend(&mut self, u: f64) -> Result<f64, fe_plant::FeError>;
    /// Plastic work dissipated so far \[J\].
    fn plastic_work(&self) -> f64;
}

impl Webbing for AnyPlant {
    fn angle(&self) -> f64 {
        AnyPlant::angle(self)
    }
    fn bend(&mut self, u: f64) -> Result<f64, fe_plant::FeError> {
        AnyPlant::bend(self, u).map(|o| o.x_after)
    }
    fn plastic_work(&self) -> f64 {
        AnyPlant::plastic_work(self)
    }
}

impl Webbing for BendingPlant {
    fn angle(&self) -> f64 {
        BendingPlant::angle(self)
    }
    fn bend(&mut self, u: f64) -> Result<f64, fe_plant::FeError> {
        BendingPlant::bend(self, u).map(|o| o.x_after)
    }
    fn plastic_work(&self) -> f64 {
        BendingPlant::plastic_work(self)
    }
}

/// A plant seen with its angles and inputs multiplied by `sign` (+1 or -1): a controller
/// that bends toward positive angles bends the webbing toward `sign`. A virgin webbing is
/// symmetric, so its mirror image is the same webbing.
#[derive(Clone)]
pub struct Mirrored<W> {
    /// The plant, in its own frame.
    pub plant: W,
    /// +1 or -1.
    pub sign: f64,
}

impl<W: Webbing> Webbing for Mirrored<W> {
    fn angle(&self) -> f64 {
        self.sign * self.plant.angle()
    }
    fn bend(&mut self, u: f64) -> Result<f64, fe_plant::FeError> {
        self.plant.bend(self.sign * u).map(|x| self.sign * x)
    }
    fn plastic_work(&self) -> f64 {
        self.plant.plastic_work()
    }
}

/// The first bend from one start plant at the input bound, computed once for every run that
/// takes it. Many runs begin with the largest bend (every far target, and every controller
/// that approaches one), and the plant is deterministic: the released angle and the plant
/// after it are a function of the start and the input, so one result serves them all, bit for
/// bit, whatever the thread count (about a ninth of the default grid's bends, and its most
/// expensive ones).
pub struct FirstBend<W> {
    /// The memoised input \[rad\] (the bound; other inputs are bent as they come).
    u: f64,
    result: std::sync::OnceLock<Result<(f64, W), fe_plant::FeError>>,
}

impl<W: Webbing> FirstBend<W> {
    /// A memo of the bend by `u` \[rad\].
    pub fn at(u: f64) -> Self {
        Self {
            u,
            result: std::sync::OnceLock::new(),
        }
    }

    /// The released angle and plant after bending `start` by `u`, if `u` is the memoised
    /// input (bit for bit); computed on the first call.
    pub fn bend(&self, start: &W, u: f64) -> Option<Result<(f64, W), fe_plant::FeError>> {
        (u.to_bits() == self.u.to_bits()).then(|| {
            self.result
                .get_or_init(|| {
                    let mut p = start.clone();
                    p.bend(u).map(|x| (x, p))
                })
                .clone()
        })
    }
}

/// `sum_k |x[k+1] - x[k]|` over the true states \[deg\].
fn plastic_rotation(states_deg: &[f64]) -> f64 {
    states_deg.windows(2).map(|w| (w[1] - w[0]).abs()).sum()
}

/// A webbing as the closed loop's plant ([`mpc::Plant`]): its first bend is taken from the
/// memo `first` when that holds it.
struct Bent<'a, W> {
    plant: W,
    first: Option<&'a FirstBend<W>>,
    bent: bool,
}

impl<W: Webbing> mpc::Plant for Bent<'_, W> {
    fn bend(&mut self, u: f64) -> Result<f64, Box<dyn std::error::Error + Send + Sync>> {
        let memo = self
            .first
            .filter(|_| !self.bent)
            .and_then(|f| f.bend(&self.plant, u));
        self.bent = true;
        let bent = match memo {
            Some(r) => r.map(|(x_after, p)| {
                self.plant = p;
                x_after
            }),
            None => self.plant.bend(u),
        };
        bent.map_err(|e| Box::new(e) as Box<dyn std::error::Error + Send + Sync>)
    }
}

/// Runs one webbing's closed loop ([`mpc::simulate`]) of `session` on `plant` (consumed)
/// with the noise stream `seed`; a first bend that `first` memoises (from this start) is
/// taken from it. The record's angles are the plant's (signed as the target); its flags are
/// judged in the rule's frame, against the session's band.
pub fn run_closed_loop<W: Webbing, P: Policy>(
    session: &mut Session<P>,
    plant: W,
    noise_sd: f64,
    seed: u64,
    first: Option<&FirstBend<W>>,
) -> Result<RunRecord, PlateError> {
    let mut sensor = mpc::Sensor::new(noise_sd, seed)
        .map_err(|e| PlateError::Input(format!("--noise-deg: {e}")))?;
    let x0 = plant.angle();
    let work0 = plant.plastic_work();
    let mut bent = Bent {
        plant,
        first,
        bent: false,
    };
    let t = mpc::simulate(session, &mut bent, x0, &mut sensor)?;
    let (band, sign) = (*session.band(), session.sign());
    let deg = |v: &[f64]| v.iter().map(|x| x.to_degrees()).collect::<Vec<f64>>();
    let x = sign * t.final_state();
    let ok = !matches!(t.end, End::PlantFailed(_));
    let success = ok && (x - band.target).abs() <= band.tolerance;
    let last_move = match t.states.as_slice() {
        [.., a, b] => (b - a).abs(),
        _ => f64::INFINITY,
    };
    let states_deg = deg(&t.states);
    Ok(RunRecord {
        plastic_rotation_deg: plastic_rotation(&states_deg),
        overbent: t
            .states
            .iter()
            .any(|&x| sign * x > band.target + band.tolerance),
        success,
        measured_converged: t.end == End::Done(DoneReason::InBand),
        stalled: ok
            && !success
            && x < band.target - band.tolerance
            && (t.end == End::Done(DoneReason::ControllerStopped)
                || last_move < 0.1 * band.tolerance),
        plant_failed: match &t.end {
            End::PlantFailed(e) => Some(e.clone()),
            End::Done(_) => None,
        },
        plastic_work_mj: 1e3 * (bent.plant.plastic_work() - work0),
        solve_s: t.decisions.iter().map(|d| d.solve_s).sum(),
        decisions: t.decisions.len(),
        measurements: session.measures(),
        states_deg,
        measured_deg: deg(&t.measured),
        measured_counts: t.measured_counts.clone(),
        end: match &t.end {
            End::Done(r) => r.name().into(),
            End::PlantFailed(_) => "plant-failed".into(),
        },
        inputs_deg: deg(&t.inputs),
        predicted_deg: deg(&t.predicted),
    })
}

/// Released angle after bending a clone of `plant` by `u`.
fn try_bend<W: Webbing>(plant: &W, u: f64) -> Result<(f64, W), fe_plant::FeError> {
    let mut p = plant.clone();
    let x = p.bend(u)?;
    Ok((x, p))
}

/// The oracle as a decision rule ([`Policy`]): for each bend, the input that lands closest to
/// the target (a bracketed Illinois search on clones of the true plant, stopped within 1 % of
/// the tolerance); when even `u_max` falls short, it bends by `u_max` and searches again at
/// the next bend (the released angle grows with the input, so the largest bend is the one
/// that leaves the fewest bends to go). It holds its own copy of the true plant, in the
/// rule's frame, and ignores the measurements: a lower bound no controller can beat, run
/// without noise.
pub struct Oracle<W> {
    plant: W,
    /// The searched input and the plant after it, which the bend it chose leaves.
    next: Option<(f64, W)>,
    bends: usize,
}

impl<W: Webbing> Oracle<W> {
    /// The oracle of the true plant `plant`, seen in the rule's frame.
    pub fn new(plant: W) -> Self {
        Self {
            plant,
            next: None,
            bends: 0,
        }
    }
}

impl<W: Webbing> Policy for Oracle<W> {
    fn choose(&mut self, _xm: f64, band: &Limits) -> Result<mpc::Choice, mpc::MpcError> {
        let failed = |e: fe_plant::FeError| mpc::MpcError::Plant {
            bend: self.bends,
            reason: e.to_string(),
        };
        let (u, xn, p) = oracle_bend(&self.plant, self.plant.angle(), band).map_err(failed)?;
        self.next = Some((u, p));
        Ok(mpc::Choice {
            u,
            predicted: xn,
            predicted_sd: None,
            p_overbend: None,
            status: None,
        })
    }

    fn observe(&mut self, _xm: f64, u: f64, _xm_next: f64) -> Result<(), mpc::MpcError> {
        match self.next.take() {
            Some((v, p)) if v.to_bits() == u.to_bits() => self.plant = p,
            _ => {
                self.plant.bend(u).map_err(|e| mpc::MpcError::Plant {
                    bend: self.bends,
                    reason: e.to_string(),
                })?;
            }
        }
        self.bends += 1;
        Ok(())
    }
}

fn oracle_bend<W: Webbing>(
    plant: &W,
    x: f64,
    lim: &Limits,
) -> Result<(f64, f64, W), fe_plant::FeError> {
    let (x_hi, p_hi) = try_bend(plant, lim.u_max)?;
    if x_hi <= lim.target {
        return Ok((lim.u_max, x_hi, p_hi));
    }
    // h(u) = x(u) - target: h(0) = x - target < 0, h(u_max) > 0.
    let (mut a, mut ha) = (0.0, x - lim.target);
    let (mut b, mut hb) = (lim.u_max, x_hi - lim.target);
    let mut best = (lim.u_max, x_hi, p_hi);
    let mut side = 0i8;
    for _ in 0..40 {
        let mut u = b - hb * (b - a) / (hb - ha);
        if !(u > a && u < b) {
            u = 0.5 * (a + b);
        }
        let (xu, pu) = try_bend(plant, u)?;
        let h = xu - lim.target;
        if h.abs() < (best.1 - lim.target).abs() {
            best = (u, xu, pu);
        }
        if h.abs() <= 0.01 * lim.tolerance {
            break;
        }
        if h < 0.0 {
            a = u;
            ha = h;
            if side == -1 {
                hb *= 0.5;
            }
            side = -1;
        } else {
            b = u;
            hb = h;
            if side == 1 {
                ha *= 0.5;
            }
            side = 1;
        }
    }
    Ok(best)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batch_names_round_trip() {
        let names = [
            "nominal",
            "S-10%",
            "S+10%",
            "S-20%",
            "S+20%",
            "t-5%",
            "t+5%",
            "E-5%",
            "E+5%",
            "d-20%",
            "d+20%",
            "fine-mesh",
            "free-gripper",
        ];
        for n in names {
            assert_eq!(n.parse::<Batch>().unwrap().to_string(), n);
        }
        let all: Vec<String> = Batch::all().iter().map(Batch::to_string).collect();
        for n in names.iter().chain(&[
            "S-30%",
            "S+30%",
            "t-10%",
            "t+10%",
            "E-10%",
            "E+10%",
            "d-40%",
            "d+40%",
            "random:50",
        ]) {
            assert!(all.iter().any(|a| a == n), "{n} is in the default grid");
        }
        assert_eq!(all.len(), 22);
        // Factors combine, in the canonical order, each at most once.
        let c: Batch = "t+5%&S-20%&fine-mesh".parse().unwrap();
        assert_eq!(c.to_string(), "S-20%&t+5%&fine-mesh");
        assert_eq!(
            (c.yield_pct, c.thickness_pct, c.fine_mesh),
            (-20.0, 5.0, true)
        );
        for bad in [
            "S10%",
            "S-10",
            "X-10%",
            "S-100%",
            "",
            "S+abc%",
            "S-10%&S+5%",
            "S-10%&",
            "nominal&S-10%",
            "fine-mesh&fine-mesh",
        ] {
            assert!(bad.parse::<Batch>().is_err(), "{bad}");
        }
    }

    #[test]
    fn batches_change_what_they_name() {
        let n = PlantConfig::default();
        let s = Batch::yield_pct(-20.0).apply(&n).unwrap();
        assert!((s.material.yield_stress / n.material.yield_stress - 0.8).abs() < 1e-12);
        let t = Batch::thickness_pct(5.0).apply(&n).unwrap();
        assert!((t.thickness / n.thickness - 1.05).abs() < 1e-12);
        assert_eq!(t.elements, n.elements);
        let f = Batch::FINE_MESH.apply(&n).unwrap();
        assert_eq!((f.elements, f.fibers), (4 * n.elements, 4 * n.fibers));
        let g = Batch::FREE_GRIPPER.apply(&n).unwrap();
        assert_eq!(g.gripper, GripperMode::Free);
        assert!(Batch::pivot_pct(20.0).apply(&g).is_err());
        assert!("d+20%&free-gripper"
            .parse::<Batch>()
            .unwrap()
            .apply(&n)
            .is_err());
        // A combination is its factors applied together.
        let c = "S-20%&t+5%&E+10%"
            .parse::<Batch>()
            .unwrap()
            .apply(&n)
            .unwrap();
        assert!((c.material.yield_stress / n.material.yield_stress - 0.8).abs() < 1e-12);
        assert!((c.thickness / n.thickness - 1.05).abs() < 1e-12);
        assert!((c.material.youngs_modulus / n.material.youngs_modulus - 1.1).abs() < 1e-12);
        assert_eq!(Batch::NOMINAL.apply(&n).unwrap(), n);
    }

    #[test]
    fn random_batches_parse_and_draw_seeded_plates_within_the_grades_ranges() {
        let r: Batch = "free-gripper&random:40".parse().unwrap();
        assert_eq!((r.random, r.free_gripper), (40, true));
        assert_eq!(r.to_string(), "random:40&free-gripper");
        assert_eq!(r.to_string().parse::<Batch>().unwrap(), r);
        for bad in [
            "random:0",
            "random:",
            "random:-3",
            "random:1.5",
            "random:10001",
            "random:5&S-10%",
            "t+5%&random:5",
            "random:5&E+1%",
            "random:5&random:6",
        ] {
            let e = bad.parse::<Batch>().unwrap_err();
            assert!(e.contains(bad) || e.contains("random"), "{bad}: {e}");
        }
        for g in fe_plant::Grade::ALL {
            let n = PlantConfig::default().with_grade(g);
            let range = g.range();
            let batch: Batch = "random:200&d+10%".parse().unwrap();
            let plates = batch.plants(&n, 7).unwrap();
            assert_eq!(plates.len(), 200);
            assert_eq!(plates, batch.plants(&n, 7).unwrap(), "seeded");
            assert_ne!(plates, batch.plants(&n, 8).unwrap(), "the seed matters");
            let tol = fe_plant::THICKNESS_TOLERANCE;
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for p in &plates {
                let (s, e) = (p.material.yield_stress, p.material.youngs_modulus);
                assert!(range.yield_stress[0] <= s && s <= range.yield_stress[1]);
                assert!(range.youngs_modulus[0] <= e && e <= range.youngs_modulus[1]);
                let dt = p.thickness / n.thickness - 1.0;
                assert!(dt.abs() <= tol + 1e-12, "{dt}");
                assert_eq!(p.material.poisson, n.material.poisson);
                let d = match (p.gripper, n.gripper) {
                    (GripperMode::Pivot { distance: a }, GripperMode::Pivot { distance: b }) => {
                        a / b
                    }
                    _ => panic!("pivot gripper expected"),
                };
                assert!((d - 1.1).abs() < 1e-12);
                lo = lo.min(s);
                hi = hi.max(s);
            }
            // 200 uniform draws span nearly the whole range (each end within 5 % of it
            // fails with probability 0.95^200 ~ 4e-5).
            let w = range.yield_stress[1] - range.yield_stress[0];
            assert!(lo < range.yield_stress[0] + 0.05 * w && hi > range.yield_stress[1] - 0.05 * w);
        }
        // A custom material has no ranges to draw from.
        let mut custom = PlantConfig::default();
        custom.material.yield_stress *= 1.01;
        let e = "random:3"
            .parse::<Batch>()
            .unwrap()
            .plants(&custom, 1)
            .unwrap_err();
        assert!(e.to_string().contains("custom"), "{e}");
        // The one plant of any other batch.
        let n = PlantConfig::default();
        assert_eq!(
            Batch::yield_pct(-10.0).plants(&n, 1).unwrap(),
            vec![Batch::yield_pct(-10.0).apply(&n).unwrap()]
        );
    }
}
