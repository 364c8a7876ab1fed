//! The latent grid (ARCHITECTURE.md §2, docs/prior.md): a cube of side `workspace` centred on the
//! object-frame origin, split into `res`³ cells.

use glam::DVec3;
use serde::{Deserialize, Serialize};

/// The grid of the structured latent.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LatentGrid {
    /// Side of the workspace cube in metres (0.14 by default).
    pub workspace: f64,
    /// Cells per side (8).
    pub res: usize,
}

impl Default for LatentGrid {
    fn default() -> Self {
        LatentGrid {
            workspace: 0.14,
            res: 8,
        }
    }
}

/// What a cell holds: part of the surface, or empty space outside or inside it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum CellState {
    /// The surface passes through the cell (it is in A*).
    Active,
    /// Empty, reached from the grid's border by the flood fill.
    Outside,
    /// Empty, enclosed by active cells.
    Inside,
}

impl LatentGrid {
    /// Cells in the grid (res³).
    pub fn cells(&self) -> usize {
        self.res * self.res * self.res
    }

    /// Side of one cell (m).
    pub fn cell_size(&self) -> f64 {
        self.workspace / self.res as f64
    }

    /// The workspace's lower corner.
    pub fn origin(&self) -> DVec3 {
        DVec3::splat(-0.5 * self.workspace)
    }

    /// ℓ = i + res·(j + res·k).
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.res * (j + self.res * k)
    }

    /// The (x, y, z) indices of cell `l`.
    pub fn coords(&self, l: usize) -> [usize; 3] {
        [
            l % self.res,
            (l / self.res) % self.res,
            l / (self.res * self.res),
        ]
    }

    /// The cell holding `p`, or `None` outside the workspace.
    pub fn cell_of(&self, p: DVec3) -> Option<usize> {
        let q = (p - self.origin()) / self.cell_size();
        let c = q.floor();
        let r = self.res as f64;
        if c.cmplt(DVec3::ZERO).any() || c.cmpge(DVec3::splat(r)).any() {
            return None;
        }
        Some(self.index(c.x as usize, c.y as usize, c.z as usize))
    }

    /// Centre of cell ℓ.
    pub fn centre(&self, l: usize) -> DVec3 {
        let [i, j, k] = self.coords(l);
        self.origin() + (DVec3::new(i as f64, j as f64, k as f64) + 0.5) * self.cell_size()
    }

    /// `p` in cell ℓ's local coordinates: [-1, 1]³ over the cell.
    pub fn local(&self, l: usize, p: DVec3) -> DVec3 {
        (p - self.centre(l)) / (0.5 * self.cell_size())
    }

    /// Whether every point lies inside the workspace.
    pub fn contains_all<'a>(&self, pts: impl IntoIterator<Item = &'a DVec3>) -> bool {
        let h = 0.5 * self.workspace;
        pts.into_iter()
            .all(|p| p.abs().cmplt(DVec3::splat(h)).all())
    }

    /// A* = the cells the surface passes through, from dense surface samples.
    pub fn active_cells(&self, surface_points: &[DVec3]) -> Vec<bool> {
        let mut a = vec![false; self.cells()];
        for p in surface_points {
            if let Some(l) = self.cell_of(*p) {
                a[l] = true;
            }
        }
        a
    }

    /// Every cell's state: active, or empty and reached from the grid's border
    /// without crossing an active cell (outside), or enclosed (inside). 6-connected.
    pub fn classify(&self, active: &[bool]) -> Vec<CellState> {
        let n = self.res;
        let mut state = vec![CellState::Inside; self.cells()];
        let mut stack = Vec::new();
        for l in 0..self.cells() {
            if active[l] {
                state[l] = CellState::Active;
                continue;
            }
            let [i, j, k] = self.coords(l);
            if i == 0 || j == 0 || k == 0 || i == n - 1 || j == n - 1 || k == n - 1 {
                state[l] = CellState::Outside;
                stack.push(l);
            }
        }
        while let Some(l) = stack.pop() {
            let [i, j, k] = self.coords(l);
            let nb = [
                (i > 0).then(|| self.index(i - 1, j, k)),
                (i + 1 < n).then(|| self.index(i + 1, j, k)),
                (j > 0).then(|| self.index(i, j - 1, k)),
                (j + 1 < n).then(|| self.index(i, j + 1, k)),
                (k > 0).then(|| self.index(i, j, k - 1)),
                (k + 1 < n).then(|| self.index(i, j, k + 1)),
            ];
            for m in nb.into_iter().flatten() {
                if state[m] == CellState::Inside {
                    state[m] = CellState::Outside;
                    stack.push(m);
                }
            }
        }
        state
    }

    /// Cells within one cell (26-neighbourhood) of an active cell: where a decoder
    /// is evaluated at all; past them space is empty (as in TRELLIS).
    pub fn support(&self, active: &[bool]) -> Vec<bool> {
        let n = self.res as i64;
        let mut s = vec![false; self.cells()];
        for l in (0..self.cells()).filter(|&l| active[l]) {
            let [i, j, k] = self.coords(l).map(|c| c as i64);
            for dk in -1..=1 {
                for dj in -1..=1 {
                    for di in -1..=1 {
                        let (a, b, c) = (i + di, j + dj, k + dk);
                        if a >= 0 && b >= 0 && c >= 0 && a < n && b < n && c < n {
                            s[self.index(a as usize, b as usize, c as usize)] = true;
                        }
                    }
                }
            }
        }
        s
    }
}
