//! Fill-reducing orderings of the assembled system's block graph for [`super::cholesky`].
//!
//! faer's approximate minimum degree (AMD) is local and greedy; on long or wide meshes its
//! factor fills far more than a nested dissection's, which splits the graph by small
//! separators recursively and orders each separator after the two halves it separates
//! (George 1973). The paper-size skirt (an annulus of 49 × 292 vertices): nnz(L) 19.7M under
//! AMD, 13.1M under METIS's multilevel nested dissection (Karypis & Kumar 1998). On square
//! cloths of a few thousand vertices the two fill alike, so the factor takes the dissection
//! only where it fills clearly less ([`super::cholesky::SparseCholesky::new`]).
//!
//! The ordering is of the block rows (vertices): each vertex's three unknowns stay together,
//! which keeps the factor's supernodes whole. METIS orders with its own fixed seed on one
//! thread, so the ordering — and every factor built on it — is the same on any thread count.

use super::assembly::BlockCsr;

/// METIS's nested-dissection ordering of `matrix`'s block graph (its off-diagonal pattern):
/// `order[k]` is the block row eliminated k-th. `None` where METIS refuses the graph (out of
/// memory) or the graph is too large for its 32-bit indices.
pub fn nested_dissection(matrix: &BlockCsr) -> Option<Vec<usize>> {
    let rows = matrix.rows();
    let mut xadj: Vec<metis_sys::idx_t> = Vec::with_capacity(rows + 1);
    let mut adjncy: Vec<metis_sys::idx_t> = Vec::with_capacity(matrix.columns.len());
    xadj.push(0);
    for r in 0..rows {
        for &c in matrix.row_columns(r) {
            if c as usize != r {
                adjncy.push(metis_sys::idx_t::try_from(c).ok()?);
            }
        }
        xadj.push(metis_sys::idx_t::try_from(adjncy.len()).ok()?);
    }
    let mut vertices = metis_sys::idx_t::try_from(rows).ok()?;
    if vertices == 0 {
        return Some(Vec::new());
    }
    let mut order = vec![0; rows];
    let mut position = vec![0; rows];
    let mut options = [0; metis_sys::METIS_NOPTIONS as usize];
    // SAFETY: `options` has METIS_NOPTIONS entries; METIS_NodeND reads `vertices` + 1 entries
    // of `xadj` and `xadj[vertices]` of `adjncy` (built above to those lengths, with every
    // neighbour in 0..vertices and the pattern symmetric, as `BlockCsr` is) and writes
    // `vertices` entries to each of `order` and `position`; a null `vwgt` means unit weights.
    let status = unsafe {
        metis_sys::METIS_SetDefaultOptions(options.as_mut_ptr());
        metis_sys::METIS_NodeND(
            &mut vertices,
            xadj.as_mut_ptr(),
            adjncy.as_mut_ptr(),
            std::ptr::null_mut(),
            options.as_mut_ptr(),
            order.as_mut_ptr(),
            position.as_mut_ptr(),
        )
    };
    if status != metis_sys::rstatus_et_METIS_OK {
        return None;
    }
    let order: Vec<usize> = order.iter().map(|&v| v as usize).collect();
    // a permutation, or nothing (never an out-of-range index into the factor's arrays)
    let mut seen = vec![false; rows];
    for &v in &order {
        if v >= rows || std::mem::replace(&mut seen[v], true) {
            return None;
        }
    }
    Some(order)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The block pattern of a `side × side` grid's 5-point stencil.
    fn grid(side: usize) -> BlockCsr {
        let pattern: Vec<Vec<u32>> = (0..side * side)
            .map(|v| {
                let (i, j) = (v % side, v / side);
                let mut row = vec![v as u32];
                if i > 0 {
                    row.push(v as u32 - 1);
                }
                if i + 1 < side {
                    row.push(v as u32 + 1);
                }
                if j > 0 {
                    row.push((v - side) as u32);
                }
                if j + 1 < side {
                    row.push((v + side) as u32);
                }
                row.sort();
                row
            })
            .collect();
        BlockCsr::from_rows(&pattern)
    }

    #[test]
    fn the_nested_dissection_is_a_permutation_that_eliminates_a_separator_last() {
        let side = 31;
        let matrix = grid(side);
        let order = nested_dissection(&matrix).unwrap();
        let mut sorted = order.clone();
        sorted.sort();
        assert_eq!(sorted, (0..side * side).collect::<Vec<_>>());
        // the block rows eliminated last separate the grid: without the last 2 × side of
        // them, a search from the first one eliminated does not reach every other vertex
        let removed: std::collections::HashSet<usize> =
            order[order.len() - 2 * side..].iter().copied().collect();
        let mut reached = vec![false; side * side];
        let mut stack = vec![order[0]];
        reached[order[0]] = true;
        while let Some(v) = stack.pop() {
            for &c in matrix.row_columns(v) {
                let c = c as usize;
                if !reached[c] && !removed.contains(&c) {
                    reached[c] = true;
                    stack.push(c);
                }
            }
        }
        let count = reached.iter().filter(|&&r| r).count();
        assert!(
            count < (side * side - removed.len()) * 3 / 4,
            "{count} of {} reached",
            side * side - removed.len()
        );
        // the same graph, the same order
        assert_eq!(nested_dissection(&matrix).unwrap(), order);
    }
}
