//! Bytes of every storage type for the paper's configuration (MODEL.md §11:
//! 10 x 10, T = 25, N = 1000), measured with `size_of`, as a markdown table.
//!
//! `cargo run --release --example sizes`

use betafit::feedback::Observation;
use betafit::plan::{self, Agent, LaneParams, PlanSpec, Workspace};
use betafit::posterior::{Posterior, Summary};
use betafit::world::random_colours;
use betafit::{metrics, Features, Lanes, Trajectory, Vec4, World};
use std::mem::size_of;

const N: usize = 1000;

fn main() {
    let mut colours = [0u8; 100];
    random_colours(1, &mut colours);
    let world = World::paper(&colours);
    let ws_lanes = plan::workspace_len(&world);
    let table = plan::value_table_len(&world);
    let rows: [(&str, String, usize); 15] = [
        ("world", "`World`".into(), size_of::<World>()),
        (
            "trajectory (up to 64 steps)",
            "`Trajectory`".into(),
            size_of::<Trajectory>(),
        ),
        (
            "planning workspace, any world",
            "`plan::Workspace`".into(),
            size_of::<Workspace>(),
        ),
        (
            "planning workspace, paper world",
            format!("`[Lanes; workspace_len] = [Lanes; {ws_lanes}]`"),
            ws_lanes * size_of::<Lanes>(),
        ),
        (
            "hypotheses",
            format!("`[Vec4; {N}]`"),
            N * size_of::<Vec4>(),
        ),
        ("log-weights", format!("`[f32; {N}]`"), N * size_of::<f32>()),
        (
            "value table for sampling (one agent)",
            format!("`[f32; value_table_len] = [f32; {table}]`"),
            table * size_of::<f32>(),
        ),
        (
            "per-lane rewards and betas",
            "`LaneParams`".into(),
            size_of::<LaneParams>(),
        ),
        (
            "posterior (borrows the two slices)",
            "`Posterior`".into(),
            size_of::<Posterior<'_>>(),
        ),
        (
            "observation (borrows its data)",
            "`Observation`".into(),
            size_of::<Observation<'_>>(),
        ),
        (
            "trajectory features",
            "`Features`".into(),
            size_of::<Features>(),
        ),
        ("planner", "`PlanSpec`".into(), size_of::<PlanSpec>()),
        ("agent", "`Agent`".into(), size_of::<Agent>()),
        (
            "posterior summary",
            "`Summary`".into(),
            size_of::<Summary>(),
        ),
        (
            "regret",
            "`metrics::Regret`".into(),
            size_of::<metrics::Regret>(),
        ),
    ];
    println!("| storage | type | bytes |");
    println!("|---|---|---:|");
    for (what, ty, bytes) in &rows {
        println!("| {what} | {ty} | {bytes} |");
    }
    // What a program holding one posterior and planning demonstrations needs
    // in static memory (the sizes above that it owns).
    let total = size_of::<World>()
        + ws_lanes * size_of::<Lanes>()
        + N * (size_of::<Vec4>() + size_of::<f32>());
    println!("| **total for one paper-world posterior** | world + workspace + hypotheses + log-weights | **{total}** |");
}
