//! Lane blocks as SSE quads: [`exp4`](super::exp4) and [`ln4`](super::ln4) applied quad by quad.

use super::Lanes;
use glam::Vec4;

/// Apply a four-lane function to each quad of a block.
#[inline(always)]
pub(super) fn map_quads(x: &Lanes, f: impl Fn(Vec4) -> Vec4) -> Lanes {
    let mut out = [0.0f32; super::LANES];
    // Fixed-size quads: no length check left for the optimiser to prove.
    let (outs, _) = out.as_chunks_mut::<4>();
    let (ins, _) = x.as_chunks::<4>();
    for (o, i) in outs.iter_mut().zip(ins) {
        *o = f(Vec4::from_array(*i)).to_array();
    }
    out
}
