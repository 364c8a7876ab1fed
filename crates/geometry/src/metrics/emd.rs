//! Exact Earth Mover's Distance between equal-size point clouds: the optimal
//! one-to-one assignment on Euclidean distances (a linear assignment problem).
//!
//! Solved with the Jonker–Volgenant algorithm (LAPJV, 1987): column reduction,
//! reduction transfer, two rounds of augmenting row reduction, then Dijkstra
//! shortest augmenting paths ([`solve_assignment_dense`]). For large instances,
//! [`solve_assignment`] runs the same shortest-augmenting-path method on a sparse
//! candidate graph (each row's cheapest columns) and then proves optimality on
//! the full matrix with the LP dual: every reduced cost c_ij − u_i − v_j must be
//! non-negative. Rows that violate it get the violating columns and are solved
//! again, until the certificate holds. Both are exact, checked in the tests
//! against brute force and in `bench/` against SciPy.
//! Hand-written because no maintained Rust crate solves dense f64 assignment at
//! this size: `pathfinding`'s Kuhn–Munkres needs integer weights and is O(n³)
//! on every instance.

use rayon::prelude::*;

/// A dense square cost matrix, row-major.
#[derive(Debug, Clone)]
pub struct CostMatrix {
    /// Rows (and columns).
    pub n: usize,
    /// The costs, row by row.
    pub data: Vec<f64>,
}

impl CostMatrix {
    /// Euclidean distances between two equal-size clouds (computed in parallel).
    pub fn euclidean(a: &[[f64; 3]], b: &[[f64; 3]]) -> CostMatrix {
        assert_eq!(a.len(), b.len(), "EMD needs clouds of equal size");
        let n = a.len();
        let mut data = vec![0.0; n * n];
        data.par_chunks_mut(n.max(1))
            .zip(a.par_iter())
            .for_each(|(row, p)| {
                for (c, q) in row.iter_mut().zip(b) {
                    let (dx, dy, dz) = (p[0] - q[0], p[1] - q[1], p[2] - q[2]);
                    *c = (dx * dx + dy * dy + dz * dz).sqrt();
                }
            });
        CostMatrix { n, data }
    }

    #[inline(always)]
    fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.n..(i + 1) * self.n]
    }
}

/// The optimal assignment: `row_to_col[i]` is the column of row `i`; `cost` is the total.
#[derive(Debug, Clone)]
pub struct Assignment {
    /// The column assigned to each row.
    pub row_to_col: Vec<usize>,
    /// The total cost of the assignment.
    pub cost: f64,
}

/// The initial phases of LAPJV on the dense matrix: column reduction, reduction
/// transfer and two rounds of augmenting row reduction. Returns (row→col,
/// col→row, column duals v, free rows). Every assigned row's column is its
/// cheapest in reduced cost c_ij − v_j.
fn jv_init(c: &CostMatrix) -> (Vec<usize>, Vec<usize>, Vec<f64>, Vec<usize>) {
    let n = c.n;
    const NONE: usize = usize::MAX;
    let mut x = vec![NONE; n]; // row -> col
    let mut y = vec![NONE; n]; // col -> row
    let mut v = vec![0.0f64; n]; // column duals
    let mut matches = vec![0u32; n];

    // Column reduction: each column goes to its cheapest row, if that row is
    // still free. The minima are found row by row, which reads memory in order.
    let mut colmin = c.row(0).to_vec();
    let mut argmin = vec![0usize; n];
    for i in 1..n {
        for (j, &h) in c.row(i).iter().enumerate() {
            if h < colmin[j] {
                colmin[j] = h;
                argmin[j] = i;
            }
        }
    }
    for j in (0..n).rev() {
        let imin = argmin[j];
        v[j] = colmin[j];
        matches[imin] += 1;
        if matches[imin] == 1 {
            x[imin] = j;
            y[j] = imin;
        }
    }
    // Reduction transfer.
    let mut free = Vec::with_capacity(n);
    for i in 0..n {
        if x[i] == NONE {
            free.push(i);
        } else if matches[i] == 1 {
            let j1 = x[i];
            let row = c.row(i);
            let mut min = f64::INFINITY;
            for j in 0..n {
                if j != j1 {
                    min = min.min(row[j] - v[j]);
                }
            }
            if min.is_finite() {
                v[j1] -= min;
            }
        }
    }
    // Augmenting row reduction, two rounds, with a step cap so that round-off
    // can't make it cycle; rows it doesn't settle go to the augmentation.
    for _ in 0..2 {
        let prev: Vec<usize> = std::mem::take(&mut free);
        let mut queue: std::collections::VecDeque<usize> = prev.into();
        let mut steps = 0usize;
        let cap = 4 * n;
        while let Some(i) = queue.pop_front() {
            steps += 1;
            if steps > cap {
                free.push(i);
                free.extend(queue.drain(..));
                break;
            }
            let row = c.row(i);
            let (mut umin, mut j1) = (row[0] - v[0], 0usize);
            let (mut usubmin, mut j2) = (f64::INFINITY, NONE);
            for j in 1..n {
                let h = row[j] - v[j];
                if h < usubmin {
                    if h >= umin {
                        usubmin = h;
                        j2 = j;
                    } else {
                        usubmin = umin;
                        umin = h;
                        j2 = j1;
                        j1 = j;
                    }
                }
            }
            let mut i0 = y[j1];
            if umin < usubmin {
                v[j1] -= usubmin - umin;
            } else if i0 != NONE && j2 != NONE {
                j1 = j2;
                i0 = y[j2];
            }
            if let Some(prev_col) = Some(x[i]).filter(|&p| p != NONE && p != j1) {
                y[prev_col] = NONE;
            }
            x[i] = j1;
            y[j1] = i;
            if i0 != NONE && i0 != i {
                x[i0] = NONE;
                if umin < usubmin {
                    queue.push_front(i0);
                } else {
                    free.push(i0);
                }
            }
        }
    }
    (x, y, v, free)
}

/// Solves min Σ_i C[i, σ(i)] over permutations σ exactly with dense LAPJV.
pub fn solve_assignment_dense(c: &CostMatrix) -> Assignment {
    let n = c.n;
    if n == 0 {
        return Assignment {
            row_to_col: vec![],
            cost: 0.0,
        };
    }
    let (mut x, mut y, mut v, free) = jv_init(c);
    const NONE: usize = usize::MAX;
    // Augmentation: a shortest alternating path from each free row (Dijkstra on
    // reduced costs), then a dual update.
    let mut d = vec![0.0f64; n];
    let mut pred = vec![0usize; n];
    let mut cols: Vec<usize> = (0..n).collect();
    for &f in &free {
        let row = c.row(f);
        for j in 0..n {
            d[j] = row[j] - v[j];
            pred[j] = f;
            cols[j] = j;
        }
        let (mut low, mut up) = (0usize, 0usize);
        let mut last = 0usize;
        let mut min = 0.0;
        let end;
        'search: loop {
            if up == low {
                // The next band of columns at the new minimum distance.
                last = low;
                min = d[cols[up]];
                up += 1;
                let mut k = up;
                while k < n {
                    let j = cols[k];
                    let h = d[j];
                    if h <= min {
                        if h < min {
                            up = low;
                            min = h;
                        }
                        cols[k] = cols[up];
                        cols[up] = j;
                        up += 1;
                    }
                    k += 1;
                }
                for &j in &cols[low..up] {
                    if y[j] == NONE {
                        end = j;
                        break 'search;
                    }
                }
            }
            // Scan the next column of the band.
            let j1 = cols[low];
            low += 1;
            let i = y[j1];
            let ri = c.row(i);
            let u1 = ri[j1] - v[j1] - min;
            let mut k = up;
            while k < n {
                let j = cols[k];
                let h = ri[j] - v[j] - u1;
                if h < d[j] {
                    pred[j] = i;
                    d[j] = h;
                    if h <= min {
                        if y[j] == NONE {
                            end = j;
                            break 'search;
                        }
                        cols[k] = cols[up];
                        cols[up] = j;
                        up += 1;
                    }
                }
                k += 1;
            }
        }
        // Columns scanned before the last band get their duals raised.
        for &j in &cols[..last] {
            v[j] += d[j] - min;
        }
        // Flip the path.
        let mut j = end;
        loop {
            let i = pred[j];
            y[j] = i;
            let next = x[i];
            x[i] = j;
            if i == f {
                break;
            }
            j = next;
        }
    }
    let cost = (0..n).map(|i| c.data[i * n + x[i]]).sum();
    Assignment {
        row_to_col: x,
        cost,
    }
}

/// EMD as the mean matched Euclidean distance of the optimal assignment.
pub fn emd(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    if a.is_empty() {
        return 0.0;
    }
    let c = CostMatrix::euclidean(a, b);
    solve_assignment(&c).cost / a.len() as f64
}

/// Candidate columns per row in the sparse phase of [`solve_assignment`].
const SPARSE_K: usize = 40;
/// Below this size the dense solver is as fast.
const SPARSE_MIN_N: usize = 256;

#[derive(Clone, Copy, PartialEq)]
struct HeapItem(f64, u32);
impl Eq for HeapItem {}
impl PartialOrd for HeapItem {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for HeapItem {
    // Reversed: BinaryHeap pops the smallest distance first.
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        o.0.total_cmp(&self.0).then(o.1.cmp(&self.1))
    }
}

/// Solves min Σ_i C[i, σ(i)] exactly: sparse shortest augmenting paths, then a
/// dual certificate on the dense matrix (see the module docs).
pub fn solve_assignment(c: &CostMatrix) -> Assignment {
    let n = c.n;
    if n < SPARSE_MIN_N {
        return solve_assignment_dense(c);
    }
    const NONE: u32 = u32::MAX;
    // Each row's SPARSE_K cheapest columns.
    let mut edges: Vec<Vec<u32>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let row = c.row(i);
            let mut idx: Vec<u32> = (0..n as u32).collect();
            let k = SPARSE_K.min(n);
            idx.select_nth_unstable_by(k - 1, |&a, &b| row[a as usize].total_cmp(&row[b as usize]));
            idx.truncate(k);
            idx.sort_unstable();
            idx
        })
        .collect();
    let (x0, y0, v0, free0) = jv_init(c);
    let to32 = |a: Vec<usize>| -> Vec<u32> {
        a.into_iter()
            .map(|j| if j == usize::MAX { NONE } else { j as u32 })
            .collect()
    };
    let (mut x, mut y, mut v) = (to32(x0), to32(y0), v0);
    let mut d = vec![f64::INFINITY; n];
    let mut pred = vec![0u32; n];
    let mut ready = vec![false; n];
    let mut touched: Vec<u32> = Vec::new();
    let mut ready_list: Vec<u32> = Vec::new();
    let mut visited_rows: Vec<u32> = Vec::new();
    let mut heap = std::collections::BinaryHeap::new();
    let max_cost = c.data.iter().fold(0.0f64, |a, &b| a.max(b.abs()));
    let tol = 1e-13 * max_cost.max(f64::MIN_POSITIVE);
    let mut free: Vec<u32> = to32(free0);
    loop {
        let mut pending = std::mem::take(&mut free);
        pending.reverse();
        while let Some(f) = pending.pop() {
            // Dijkstra over columns from free row f on reduced costs.
            for &j in &touched {
                d[j as usize] = f64::INFINITY;
                ready[j as usize] = false;
            }
            touched.clear();
            ready_list.clear();
            visited_rows.clear();
            heap.clear();
            let rf = c.row(f as usize);
            for &j in &edges[f as usize] {
                let h = rf[j as usize] - v[j as usize];
                d[j as usize] = h;
                pred[j as usize] = f;
                touched.push(j);
                heap.push(HeapItem(h, j));
            }
            visited_rows.push(f);
            let mut end = NONE;
            let mut min = 0.0;
            while let Some(HeapItem(dj, j)) = heap.pop() {
                let ju = j as usize;
                if ready[ju] || dj > d[ju] {
                    continue;
                }
                if y[ju] == NONE {
                    end = j;
                    min = dj;
                    break;
                }
                ready[ju] = true;
                ready_list.push(j);
                let i = y[ju] as usize;
                visited_rows.push(i as u32);
                let ri = c.row(i);
                let u1 = ri[ju] - v[ju] - dj;
                for &j2 in &edges[i] {
                    let j2u = j2 as usize;
                    if ready[j2u] {
                        continue;
                    }
                    let h = ri[j2u] - v[j2u] - u1;
                    if h < d[j2u] {
                        if d[j2u] == f64::INFINITY {
                            touched.push(j2);
                        }
                        d[j2u] = h;
                        pred[j2u] = i as u32;
                        heap.push(HeapItem(h, j2));
                    }
                }
            }
            if end == NONE {
                // The sparse graph has no augmenting path from f: give every row
                // this search reached all its columns, and search again.
                for &r in &visited_rows {
                    edges[r as usize] = (0..n as u32).collect();
                }
                pending.push(f);
                continue;
            }
            for &j in &ready_list {
                v[j as usize] += d[j as usize] - min;
            }
            let mut j = end;
            loop {
                let i = pred[j as usize];
                y[j as usize] = i;
                let next = x[i as usize];
                x[i as usize] = j;
                if i == f {
                    break;
                }
                j = next;
            }
        }
        // Dual certificate: with u_i = c_i,x(i) − v_x(i), every reduced cost
        // must be ≥ 0. Violating rows get those columns and are freed.
        let violations: Vec<(usize, Vec<u32>)> = (0..n)
            .into_par_iter()
            .filter_map(|i| {
                let row = c.row(i);
                let xi = x[i] as usize;
                let ui = row[xi] - v[xi];
                if min_reduced(row, &v) - ui >= -tol {
                    return None;
                }
                let bad: Vec<u32> = (0..n)
                    .filter(|&j| row[j] - v[j] - ui < -tol)
                    .map(|j| j as u32)
                    .collect();
                Some((i, bad))
            })
            .collect();
        if violations.is_empty() {
            break;
        }
        for (i, bad) in violations {
            let e = &mut edges[i];
            e.extend(bad);
            e.sort_unstable();
            e.dedup();
            let xi = x[i];
            y[xi as usize] = NONE;
            x[i] = NONE;
            free.push(i as u32);
        }
    }
    let row_to_col: Vec<usize> = x.iter().map(|&j| j as usize).collect();
    let cost = (0..n).map(|i| c.data[i * n + row_to_col[i]]).sum();
    Assignment { row_to_col, cost }
}

/// min_j (row_j − v_j), in four lanes so that it vectorises.
fn min_reduced(row: &[f64], v: &[f64]) -> f64 {
    let mut m = [f64::INFINITY; 4];
    let (rc, vc) = (row.chunks_exact(4), v.chunks_exact(4));
    let (rr, vr) = (rc.remainder(), vc.remainder());
    for (r, w) in rc.zip(vc) {
        for k in 0..4 {
            let h = r[k] - w[k];
            m[k] = if h < m[k] { h } else { m[k] };
        }
    }
    let mut out = m[0].min(m[1]).min(m[2].min(m[3]));
    for (r, w) in rr.iter().zip(vr) {
        out = out.min(r - w);
    }
    out
}
