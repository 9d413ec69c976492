//! How one cell's `V_t` follows from its four-move neighbours (the factored
//! and the locally shifted update), applied over rows as a stencil.

use super::rows::{segments, Span};
use super::ZERO;
use crate::math::{Block, KernelBlock, Lanes, Quads};
use crate::world::{ACTIONS, MAX_HEIGHT};

/// How one cell's `V_t` follows from the four-move neighbours of the
/// per-cell buffer (`expo`) and of `Y` (`backup`).
pub(super) trait CellRule<B: Block>: Copy {
    /// `V_t` of a cell whose moves reach `e[b]` and `y[b]` (up, down, left, right).
    fn value(self, e: [&Lanes; ACTIONS], y: [&Lanes; ACTIONS]) -> B;
}

/// Four-move sum of one buffer.
#[inline(always)]
fn sum4<B: Block>(v: [&Lanes; ACTIONS]) -> B {
    (B::load(v[0]).add(B::load(v[1]))).add(B::load(v[2]).add(B::load(v[3])))
}

/// The factored update: the buffer holds `E = exp(z - shift)`, so
/// `V = (ln sum_a E(m_a) + shift) / beta + c2 sum_b Y(m_b)`: one exponential
/// per cell, shared by the four cells that move onto it.
#[derive(Clone, Copy)]
pub(super) struct Factored<B> {
    pub(super) shift: B,
    pub(super) inv_beta: B,
    pub(super) c2: B,
}

impl<B: Block> CellRule<B> for Factored<B> {
    #[inline(always)]
    fn value(self, e: [&Lanes; ACTIONS], y: [&Lanes; ACTIONS]) -> B {
        let lg = sum4::<B>(e).ln().add(self.shift);
        lg.mul(self.inv_beta).add(sum4::<B>(y).mul(self.c2))
    }
}

/// A difference below which `exp` is less than half an f32 ulp of 1
/// (`exp(-17) = 4.1e-8 < 2^-24 = 6.0e-8`, with room for the approximation's
/// few ulp).
const FAR_BELOW: f32 = -17.0;

/// The update when `z` spans too much for one shift per lane: the buffer
/// holds `z = beta c1 Y` itself, and each cell subtracts its own largest
/// neighbour, `V = (m + ln sum_a exp(z(m_a) - m)) / beta + c2 sum_b Y(m_b)`
/// with `m = max_a z(m_a)`. The sum is taken in pairs, `(1 + exp(-|z_0 -
/// z_1|))` and the same for moves 2 and 3, the pair with the lower maximum
/// scaled by `exp` of the maxima's difference: three exponentials per cell,
/// none above 1, so nothing overflows and the sum lies in `[1, 4]`. (A term
/// below `exp(-87)` is taken as `exp(-87)`, which adds nothing in f32 to a
/// sum of at least 1.)
#[derive(Clone, Copy)]
pub(super) struct LocalShift<B> {
    pub(super) inv_beta: B,
    pub(super) c2: B,
}

impl<B: KernelBlock> CellRule<B> for LocalShift<B> {
    #[inline(always)]
    fn value(self, z: [&Lanes; ACTIONS], y: [&Lanes; ACTIONS]) -> B {
        let z = z.map(|v| B::load(v));
        let below = |v: B| v.max(B::splat(-87.0)).exp_in_range();
        let (m01, m23) = (z[0].max(z[1]), z[2].max(z[3]));
        let m = m01.max(m23);
        let (d01, d23) = (z[0].min(z[1]).sub(m01), z[2].min(z[3]).sub(m23));
        let dd = m01.min(m23).sub(m);
        let y_term = sum4::<B>(y).mul(self.c2);
        if d01.max(d23).max(dd).all_le(B::splat(FAR_BELOW)) {
            // Every other move is at least 17 below the best: each term is
            // under half an f32 ulp of 1, so the sum rounds to exactly 1 and
            // its log to +0, which is what the full path computes.
            return B::splat(0.0).add(m).mul(self.inv_beta).add(y_term);
        }
        let one = B::splat(1.0);
        let (e01, e23) = (one.add(below(d01)), one.add(below(d23)));
        let x = below(dd);
        let s = m01.select_ge(m23, e01.add(e23.mul(x)), e23.add(e01.mul(x)));
        let lg = s.ln().add(m);
        lg.mul(self.inv_beta).add(y_term)
    }
}

/// The [`LocalShift`] update on the portable block, out of line: one copy of
/// its three exponentials per cell, rather than one per backward pass
/// instantiated (each visitor type makes one), saves about 14 KiB of flash
/// per instance on a Cortex-M4; a wide-spread step costs one call.
#[inline(never)]
pub(super) fn local_rows_called(
    dims: (usize, usize),
    z: &[Lanes],
    backup: &[Lanes],
    value: &mut [Lanes],
    spans: &[Span; MAX_HEIGHT],
    (inv_beta, eps): (Lanes, f32),
) {
    let rule = LocalShift {
        inv_beta: Quads::load(&inv_beta),
        c2: Quads::splat(eps / 3.0),
    };
    stencil_rows::<Quads, _>(dims, z, backup, value, spans, rule);
}

/// `V_t` on the cells of `spans` by `rule`, from `buf` and `Y` known one move
/// around, the four-move neighbours taken as a row stencil (a move off the
/// grid lands on the cell itself), so no index is computed per cell. The
/// goal's entry is not meaningful and is overwritten by the caller.
#[inline(always)]
pub(super) fn stencil_rows<B: Block, R: CellRule<B>>(
    (w, h): (usize, usize),
    buf: &[Lanes],
    backup: &[Lanes],
    value: &mut [Lanes],
    spans: &[Span; MAX_HEIGHT],
    rule: R,
) {
    fn row_of(a: &[Lanes], y: usize, w: usize) -> &[Lanes] {
        a.get(y * w..(y + 1) * w).unwrap_or_default()
    }
    fn at(a: &[Lanes], x: usize) -> &Lanes {
        a.get(x).unwrap_or(&ZERO)
    }
    fn tail(a: &[Lanes], from: usize) -> &[Lanes] {
        a.get(from..).unwrap_or_default()
    }
    for (y, x0, x1, base) in segments(spans, w, h) {
        let (re, ry) = (row_of(buf, y, w), row_of(backup, y, w));
        let (ue, uy) = if y > 0 {
            (row_of(buf, y - 1, w), row_of(backup, y - 1, w))
        } else {
            (re, ry)
        };
        let (de, dy) = if y + 1 < h {
            (row_of(buf, y + 1, w), row_of(backup, y + 1, w))
        } else {
            (re, ry)
        };
        let out = value.get_mut(base..base + w).unwrap_or_default();
        if w == 1 {
            if let Some(o) = out.first_mut() {
                let (xe, xy) = (at(re, 0), at(ry, 0));
                rule.value(
                    [at(ue, 0), at(de, 0), xe, xe],
                    [at(uy, 0), at(dy, 0), xy, xy],
                )
                .store(o);
            }
            continue;
        }
        // Interior columns: left is x - 1, right is x + 1.
        let (i0, i1) = (x0.max(1), x1.min(w - 1));
        if i0 < i1 {
            let interior = out
                .get_mut(i0..i1)
                .unwrap_or_default()
                .iter_mut()
                .zip(tail(ue, i0).iter().zip(tail(de, i0)))
                .zip(tail(re, i0 - 1).iter().zip(tail(re, i0 + 1)))
                .zip(tail(uy, i0).iter().zip(tail(dy, i0)))
                .zip(tail(ry, i0 - 1).iter().zip(tail(ry, i0 + 1)));
            for ((((o, (ue, de)), (le, rie)), (uy, dy)), (ly, riy)) in interior {
                rule.value([ue, de, le, rie], [uy, dy, ly, riy]).store(o);
            }
        }
        // Edges: a move off the grid stays on the cell itself.
        if x0 == 0 {
            let v = rule.value(
                [at(ue, 0), at(de, 0), at(re, 0), at(re, 1)],
                [at(uy, 0), at(dy, 0), at(ry, 0), at(ry, 1)],
            );
            if let Some(o) = out.first_mut() {
                v.store(o);
            }
        }
        let last = w - 1;
        if x1 == w {
            let v = rule.value(
                [at(ue, last), at(de, last), at(re, last - 1), at(re, last)],
                [at(uy, last), at(dy, last), at(ry, last - 1), at(ry, last)],
            );
            if let Some(o) = out.get_mut(last) {
                v.store(o);
            }
        }
    }
}
