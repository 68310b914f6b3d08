//! The fiber states of a mesh, stored one array per field (structure of arrays), so that a
//! section's fibers are contiguous runs of `f64` that the section's return map reads and
//! writes with whole vectors ([`crate::section::Section::evaluate_fibers`]).

use std::ops::Range;

use crate::material::FiberState;

/// Every fiber's state, field by field: fiber `i` is
/// `(eps_p_x[i], eps_p_y[i], back_stress[i], eps_bar[i])` ([`FiberState`]).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FiberStates {
    eps_p_x: Vec<f64>,
    eps_p_y: Vec<f64>,
    back_stress: Vec<f64>,
    eps_bar: Vec<f64>,
}

impl FiberStates {
    /// `n` virgin fibers (every field zero).
    pub fn new(n: usize) -> Self {
        Self {
            eps_p_x: vec![0.0; n],
            eps_p_y: vec![0.0; n],
            back_stress: vec![0.0; n],
            eps_bar: vec![0.0; n],
        }
    }

    /// The states of `states`, in order.
    pub fn from_states(states: &[FiberState]) -> Self {
        Self {
            eps_p_x: states.iter().map(|s| s.eps_p_x).collect(),
            eps_p_y: states.iter().map(|s| s.eps_p_y).collect(),
            back_stress: states.iter().map(|s| s.back_stress).collect(),
            eps_bar: states.iter().map(|s| s.eps_bar).collect(),
        }
    }

    /// Number of fibers.
    pub fn len(&self) -> usize {
        self.eps_p_x.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.eps_p_x.is_empty()
    }

    /// Fiber `i`.
    pub fn get(&self, i: usize) -> FiberState {
        self.all().get(i)
    }

    /// Every fiber, in order.
    pub fn to_vec(&self) -> Vec<FiberState> {
        (0..self.len()).map(|i| self.get(i)).collect()
    }

    /// Every fiber, read-only.
    pub fn all(&self) -> Fibers<'_> {
        self.view(0..self.len())
    }

    /// Every fiber, writable.
    pub fn all_mut(&mut self) -> FibersMut<'_> {
        let n = self.len();
        self.view_mut(0..n)
    }

    /// The fibers `range`, read-only.
    pub fn view(&self, range: Range<usize>) -> Fibers<'_> {
        Fibers {
            eps_p_x: &self.eps_p_x[range.clone()],
            eps_p_y: &self.eps_p_y[range.clone()],
            back_stress: &self.back_stress[range.clone()],
            eps_bar: &self.eps_bar[range],
        }
    }

    /// The fibers `range`, writable.
    pub fn view_mut(&mut self, range: Range<usize>) -> FibersMut<'_> {
        FibersMut {
            eps_p_x: &mut self.eps_p_x[range.clone()],
            eps_p_y: &mut self.eps_p_y[range.clone()],
            back_stress: &mut self.back_stress[range.clone()],
            eps_bar: &mut self.eps_bar[range],
        }
    }

    /// Whether every plastic strain is finite.
    pub fn plastic_strains_finite(&self) -> bool {
        self.eps_p_x
            .iter()
            .chain(&self.eps_p_y)
            .all(|v| v.is_finite())
    }
}

/// A run of fibers of [`FiberStates`], read-only.
#[derive(Debug, Clone, Copy)]
pub struct Fibers<'a> {
    /// Plastic strains along the beam axis.
    pub eps_p_x: &'a [f64],
    /// Plastic strains across the width.
    pub eps_p_y: &'a [f64],
    /// Back stresses \[Pa\].
    pub back_stress: &'a [f64],
    /// Accumulated plastic strains.
    pub eps_bar: &'a [f64],
}

impl<'a> Fibers<'a> {
    /// Number of fibers.
    pub fn len(&self) -> usize {
        self.eps_p_x.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.eps_p_x.is_empty()
    }

    /// Fiber `i`.
    #[inline(always)]
    pub fn get(&self, i: usize) -> FiberState {
        FiberState {
            eps_p_x: self.eps_p_x[i],
            eps_p_y: self.eps_p_y[i],
            back_stress: self.back_stress[i],
            eps_bar: self.eps_bar[i],
        }
    }

    /// The fibers `range` of this run.
    pub fn sub(&self, range: Range<usize>) -> Fibers<'a> {
        Fibers {
            eps_p_x: &self.eps_p_x[range.clone()],
            eps_p_y: &self.eps_p_y[range.clone()],
            back_stress: &self.back_stress[range.clone()],
            eps_bar: &self.eps_bar[range],
        }
    }
}

/// A run of fibers of [`FiberStates`], writable.
#[derive(Debug)]
pub struct FibersMut<'a> {
    /// Plastic strains along the beam axis.
    pub eps_p_x: &'a mut [f64],
    /// Plastic strains across the width.
    pub eps_p_y: &'a mut [f64],
    /// Back stresses \[Pa\].
    pub back_stress: &'a mut [f64],
    /// Accumulated plastic strains.
    pub eps_bar: &'a mut [f64],
}

impl FibersMut<'_> {
    /// Number of fibers.
    pub fn len(&self) -> usize {
        self.eps_p_x.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.eps_p_x.is_empty()
    }

    /// Sets fiber `i`.
    #[inline(always)]
    pub fn set(&mut self, i: usize, st: FiberState) {
        self.eps_p_x[i] = st.eps_p_x;
        self.eps_p_y[i] = st.eps_p_y;
        self.back_stress[i] = st.back_stress;
        self.eps_bar[i] = st.eps_bar;
    }

    /// The fibers `range` of this run, writable for as long as the borrow of `self`.
    pub fn sub(&mut self, range: Range<usize>) -> FibersMut<'_> {
        FibersMut {
            eps_p_x: &mut self.eps_p_x[range.clone()],
            eps_p_y: &mut self.eps_p_y[range.clone()],
            back_stress: &mut self.back_stress[range.clone()],
            eps_bar: &mut self.eps_bar[range],
        }
    }

    /// Copies every state of `from` (of the same length) into these fibers.
    pub fn copy_from(&mut self, from: Fibers<'_>) {
        self.eps_p_x.copy_from_slice(from.eps_p_x);
        self.eps_p_y.copy_from_slice(from.eps_p_y);
        self.back_stress.copy_from_slice(from.back_stress);
        self.eps_bar.copy_from_slice(from.eps_bar);
    }
}
