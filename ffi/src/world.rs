//! Worlds, trajectories' features and hypothesis spaces.

use super::{
    bf_features, bf_status, bf_trajectory, check_magnitude, put_outside, read, slice, slice_mut,
    span, status, tag, write, FfiResult,
};
use betafit::world::{World, WorldConfig, MAX_CELLS};

/// Words of a `bf_world`.
pub const BF_WORLD_WORDS: usize = 40;

/// A validated gridworld, in caller memory. Plain data: it may be copied
/// freely (`memcpy`, assignment) and needs no cleanup.
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy)]
pub struct bf_world {
    _opaque: [u64; BF_WORLD_WORDS],
}

/// The configuration of a world.
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct bf_world_config {
    /// Columns, 1..=16.
    pub width: u32,
    /// Rows, 1..=16.
    pub height: u32,
    /// Colour of every cell (`y * width + x`), each 0 to 3.
    pub colours: *const u8,
    /// `width * height`.
    pub n_colours: usize,
    /// The terminal goal cell.
    pub goal: u32,
    /// Transition noise in [0, 1]: the intended move happens with probability `1 - eps`.
    pub eps: f32,
    /// Largest number of transitions per trajectory, 1..=64.
    pub horizon: u32,
    /// Reward for entering the goal (|goal_reward| <= BF_MAX_MAGNITUDE).
    pub goal_reward: f32,
}

/// Plain-data form of a world: every bit pattern is a value, and
/// [`WorldRaw::world`] re-validates it on every use, so that a corrupted
/// object gives a status, never a panic.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct WorldRaw {
    pub width: u8,
    pub height: u8,
    pub goal: u16,
    pub horizon: u16,
    pub _pad: u16,
    pub eps: f32,
    pub goal_reward: f32,
    pub colours: [u8; MAX_CELLS],
}

impl WorldRaw {
    pub fn from_world(w: &World) -> Self {
        let mut colours = [0u8; MAX_CELLS];
        for (d, s) in colours.iter_mut().zip(w.colours()) {
            *d = *s;
        }
        WorldRaw {
            width: w.width() as u8,
            height: w.height() as u8,
            goal: w.goal() as u16,
            horizon: w.horizon() as u16,
            _pad: 0,
            eps: w.eps(),
            goal_reward: w.goal_reward(),
            colours,
        }
    }

    pub fn world(&self) -> FfiResult<World> {
        let cells = usize::from(self.width) * usize::from(self.height);
        let colours = self.colours.get(..cells).ok_or(bf_status::GridSize)?;
        check_magnitude(self.goal_reward)?;
        Ok(World::new(&WorldConfig {
            width: self.width.into(),
            height: self.height.into(),
            colours,
            goal: self.goal.into(),
            eps: self.eps,
            horizon: self.horizon.into(),
            goal_reward: self.goal_reward,
        })?)
    }

    /// The world an object stored at its `_init`: `StorageCorrupt` when it
    /// no longer validates (the object was overwritten since).
    pub fn stored(&self) -> FfiResult<World> {
        self.world().map_err(|_| bf_status::StorageCorrupt)
    }

    /// The bytes that identify the configuration (for image checks).
    pub fn feed(&self, crc: &mut super::crc32::Crc32) {
        crc.update(&[self.width, self.height]);
        crc.update(&self.goal.to_le_bytes());
        crc.update(&self.horizon.to_le_bytes());
        crc.update(&self.eps.to_bits().to_le_bytes());
        crc.update(&self.goal_reward.to_bits().to_le_bytes());
        let cells = usize::from(self.width) * usize::from(self.height);
        crc.update(self.colours.get(..cells).unwrap_or(&[]));
    }
}

/// The Rust side of a `bf_world`.
#[repr(C)]
pub(crate) struct WorldHandle {
    magic: u64,
    raw: WorldRaw,
}

const _: () = {
    use core::mem::{align_of, size_of};
    assert!(size_of::<WorldHandle>() <= size_of::<bf_world>());
    assert!(align_of::<WorldHandle>() <= align_of::<bf_world>());
};

/// The validated world of a `bf_world` pointer.
///
/// # Safety
/// `w` is NULL or points to a live `bf_world`.
pub(crate) unsafe fn world_of(w: *const bf_world) -> FfiResult<World> {
    // SAFETY: forwarded; `WorldHandle` is plain data that fits in a `bf_world`.
    let h = unsafe { read(w.cast::<WorldHandle>()) }?;
    tag::check(h.magic, tag::WORLD)?;
    h.raw.world()
}

/// Store a validated world into a `bf_world`.
///
/// # Safety
/// `out` is NULL or points to writable `bf_world` memory.
unsafe fn store(out: *mut bf_world, world: &World) -> FfiResult<()> {
    // SAFETY: forwarded; `WorldHandle` fits in a `bf_world` (asserted above).
    let h = unsafe { write(out.cast::<WorldHandle>()) }?;
    *h = WorldHandle {
        magic: tag::WORLD,
        raw: WorldRaw::from_world(world),
    };
    Ok(())
}

/// The caller's colour map of `n` bytes at `p`. A map longer than any grid
/// is not read: it is handed on empty, so that the core reports what it
/// reports for any map of the wrong length (`ColourMapLength`, after
/// `GridSize`), also for an absurd `n` such as `SIZE_MAX`.
///
/// # Safety
/// `p` is valid for `n` bytes (see [`slice`]).
unsafe fn colour_map<'a>(p: *const u8, n: usize) -> FfiResult<&'a [u8]> {
    if n > MAX_CELLS {
        return Ok(&[]);
    }
    // SAFETY: forwarded.
    unsafe { slice(p, n) }
}

/// Initialise a world from a configuration.
#[no_mangle]
pub unsafe extern "C" fn bf_world_init(
    world: *mut bf_world,
    config: *const bf_world_config,
) -> bf_status {
    status((|| {
        super::check_ptr(world)?;
        // SAFETY: the caller guarantees `config` and its colour array.
        let c = unsafe { read(config) }?;
        // SAFETY: as above.
        let colours = unsafe { colour_map(c.colours, c.n_colours) }?;
        check_magnitude(c.goal_reward)?;
        let w = World::new(&WorldConfig {
            width: c.width as usize,
            height: c.height as usize,
            colours,
            goal: c.goal as usize,
            eps: c.eps,
            horizon: c.horizon as usize,
            goal_reward: c.goal_reward,
        })?;
        // SAFETY: `world` checked above; the caller guarantees it is writable.
        unsafe { store(world, &w) }
    })())
}

/// Initialise the paper's world (10 x 10, goal bottom-right, eps = 0.1,
/// T = 25, R_goal = 0) with the given colours (`n_colours` = 100).
#[no_mangle]
pub unsafe extern "C" fn bf_world_init_paper(
    world: *mut bf_world,
    colours: *const u8,
    n_colours: usize,
) -> bf_status {
    status((|| {
        super::check_ptr(world)?;
        // SAFETY: the caller guarantees `n_colours` bytes at `colours`.
        let colours = unsafe { colour_map(colours, n_colours) }?;
        let w = World::new(&WorldConfig {
            width: 10,
            height: 10,
            colours,
            goal: 99,
            eps: 0.1,
            horizon: 25,
            goal_reward: 0.0,
        })?;
        // SAFETY: checked above; writable by the caller's contract.
        unsafe { store(world, &w) }
    })())
}

/// Fill `colours[..colours_len]` with a random colour map from a seed (a
/// convenience: the same map as the Rust `world::random_colours`).
#[no_mangle]
pub unsafe extern "C" fn bf_colours_random(
    seed: u64,
    colours: *mut u8,
    colours_len: usize,
) -> bf_status {
    status((|| {
        // SAFETY: the caller guarantees `colours_len` writable bytes.
        let out = unsafe { slice_mut(colours, colours_len) }?;
        betafit::world::random_colours(seed, out);
        Ok(())
    })())
}

/// Facts about a world.
#[allow(non_camel_case_types)]
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct bf_world_info {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// `width * height`.
    pub cells: u32,
    /// The goal cell.
    pub goal: u32,
    /// The horizon.
    pub horizon: u32,
    /// Transition noise.
    pub eps: f32,
    /// Reward for entering the goal.
    pub goal_reward: f32,
}

/// Describe a world.
#[no_mangle]
pub unsafe extern "C" fn bf_world_get_info(
    world: *const bf_world,
    out: *mut bf_world_info,
) -> bf_status {
    status((|| {
        // SAFETY: the caller guarantees `world`.
        let w = unsafe { world_of(world) }?;
        let info = bf_world_info {
            width: w.width() as u32,
            height: w.height() as u32,
            cells: w.cells() as u32,
            goal: w.goal() as u32,
            horizon: w.horizon() as u32,
            eps: w.eps(),
            goal_reward: w.goal_reward(),
        };
        // SAFETY: the caller guarantees `out`.
        unsafe { put_outside(out, &[span(world, 1)], info) }
    })())
}

/// Check that the world can produce a trajectory: `BF_STATUS_OK`, or the
/// status of the first problem (shape, length, cell, action, step after the
/// goal, impossible transition).
#[no_mangle]
pub unsafe extern "C" fn bf_world_check(
    world: *const bf_world,
    trajectory: *const bf_trajectory,
) -> bf_status {
    status((|| {
        // SAFETY: the caller guarantees `world` and `trajectory` with its arrays.
        let w = unsafe { world_of(world) }?;
        // SAFETY: as above.
        let t = unsafe { super::trajectory(read(trajectory)?) }?;
        Ok(w.check(&t)?)
    })())
}

/// Features of a trajectory with discount `gamma` in [0, 1] (1: plain counts).
#[no_mangle]
pub unsafe extern "C" fn bf_world_features(
    world: *const bf_world,
    trajectory: *const bf_trajectory,
    gamma: f32,
    out: *mut bf_features,
) -> bf_status {
    status((|| {
        // SAFETY: the caller guarantees `world` and `trajectory` with its arrays.
        let w = unsafe { world_of(world) }?;
        // SAFETY: as above.
        let t = unsafe { super::trajectory(read(trajectory)?) }?;
        w.check(&t)?;
        betafit::error::check_discount(gamma)?;
        let f = w.features(&t, gamma);
        let f = bf_features {
            phi: f.phi.to_array(),
            goal: f.goal,
        };
        // SAFETY: the caller guarantees `out`.
        unsafe { put_outside(out, &[span(world, 1)], f) }
    })())
}

/// Fill `out[..out_len]` (`out_len = 4 N`, N in 1..=4096) with the N points of the
/// super-Fibonacci spiral on the unit sphere, the default hypothesis space.
#[no_mangle]
pub unsafe extern "C" fn bf_hypotheses_fibonacci(out: *mut f32, out_len: usize) -> bf_status {
    status((|| {
        if !out_len.is_multiple_of(4) {
            return Err(bf_status::LengthMismatch);
        }
        let n = out_len / 4;
        super::hypothesis_count(n)?;
        // SAFETY: the caller guarantees `out_len` writable floats.
        let out = unsafe { slice_mut(out, out_len) }?;
        let (points, _) = out.as_chunks_mut::<4>();
        for (i, p) in points.iter_mut().enumerate() {
            *p = betafit::posterior::super_fibonacci_point(i, n).to_array();
        }
        Ok(())
    })())
}
