//! Grid dynamics (MODEL.md §1) and trajectories (§2–3).
//!
//! A [`World`] is a small `Copy` value: the colour map, the goal, the noise and
//! the horizon. Successor cells are computed on demand from the grid geometry,
//! so a world costs a few hundred bytes whatever its size.

use crate::error::Error;
use glam::Vec4;

/// Largest grid width.
pub const MAX_WIDTH: usize = 16;
/// Largest grid height.
pub const MAX_HEIGHT: usize = 16;
/// Largest number of cells.
pub const MAX_CELLS: usize = MAX_WIDTH * MAX_HEIGHT;
/// Largest horizon (transitions per trajectory).
pub const MAX_HORIZON: usize = 64;
/// Number of actions: Up, Down, Left, Right.
pub const ACTIONS: usize = 4;
/// Number of tile colours (reward features).
pub const COLOURS: usize = 4;

/// The four actions, in MODEL.md's order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Action {
    /// `y - 1`.
    Up = 0,
    /// `y + 1`.
    Down = 1,
    /// `x - 1`.
    Left = 2,
    /// `x + 1`.
    Right = 3,
}

/// Where an action can lead: at most four distinct cells with their
/// probabilities (cells that coincide at a wall are merged).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Successors {
    cells: [u16; ACTIONS],
    probs: [f32; ACTIONS],
    len: u8,
}

impl Successors {
    /// The successor cells and their probabilities, in order of first appearance.
    pub fn iter(&self) -> impl Iterator<Item = (usize, f32)> + '_ {
        self.cells[..self.len as usize]
            .iter()
            .zip(&self.probs[..self.len as usize])
            .map(|(&c, &p)| (c as usize, p))
    }

    /// Number of distinct successor cells.
    pub fn len(&self) -> usize {
        self.len as usize
    }

    /// Always false: every action has a successor.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Probability of landing in `cell` (0 if it is not a successor).
    pub fn prob(&self, cell: usize) -> f32 {
        self.iter()
            .filter(|&(c, _)| c == cell)
            .map(|(_, p)| p)
            .sum()
    }
}

/// The configuration of a world, before validation.
///
/// [`World::new`] checks every field and names the first that is wrong:
///
/// ```
/// use betafit::{Error, World, WorldConfig, MAX_HORIZON};
///
/// // A 2 x 2 grid, one colour per cell (row by row), the goal bottom-right.
/// let config = WorldConfig {
///     width: 2,
///     height: 2,
///     colours: &[0, 1, 2, 3],
///     goal: 3,
///     eps: 0.1,
///     horizon: 8,
///     goal_reward: 0.0,
/// };
/// assert_eq!(World::new(&config)?.cells(), 4);
///
/// let short = WorldConfig { colours: &[0, 1, 2], ..config };
/// assert_eq!(
///     World::new(&short),
///     Err(Error::ColourMapLength { expected: 4, got: 3 })
/// );
/// let off_grid = WorldConfig { goal: 4, ..config };
/// assert_eq!(
///     World::new(&off_grid),
///     Err(Error::GoalOutOfRange { goal: 4, cells: 4 })
/// );
/// let too_long = WorldConfig { horizon: MAX_HORIZON + 1, ..config };
/// assert_eq!(
///     World::new(&too_long),
///     Err(Error::Horizon { horizon: MAX_HORIZON + 1 })
/// );
/// # Ok::<(), Error>(())
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WorldConfig<'a> {
    /// Grid width (columns).
    pub width: usize,
    /// Grid height (rows).
    pub height: usize,
    /// Colour of every cell, `y * width + x`, each in `0..4`.
    pub colours: &'a [u8],
    /// The terminal goal cell.
    pub goal: usize,
    /// Transition noise: the intended move happens with probability `1 - eps`.
    pub eps: f32,
    /// Largest number of transitions per trajectory.
    pub horizon: usize,
    /// Reward for entering the goal.
    pub goal_reward: f32,
}

/// A validated gridworld. `Copy`, a few hundred bytes, no pointers.
///
/// ```
/// use betafit::world::Action;
/// use betafit::{Vec4, World, WorldConfig};
///
/// // A 4 x 3 room: red floor (colour 0), a blue puddle (colour 1) in the
/// // middle row, the goal top-right; the intended move happens with
/// // probability 1 - eps = 0.7, each other move with eps / 3 = 0.1.
/// let world = World::new(&WorldConfig {
///     width: 4,
///     height: 3,
///     colours: &[0, 0, 0, 0, 0, 1, 1, 0, 0, 0, 0, 0],
///     goal: 3,
///     eps: 0.3,
///     horizon: 10,
///     goal_reward: 1.0,
/// })?;
/// assert_eq!((world.cells(), world.goal()), (12, 3));
///
/// // Right from the top-left corner: cell 1 with 0.7, cell 4 below with 0.1,
/// // and Up and Left both bump into the wall: staying, merged, has 0.2.
/// let next = world.successors(0, Action::Right as usize);
/// assert_eq!(next.len(), 3);
/// for (cell, p) in [(1, 0.7), (4, 0.1), (0, 0.2)] {
///     assert!((next.prob(cell) - p).abs() < 1e-6);
/// }
///
/// // Landing rewards: the colour's weight, R_goal into the goal, and
/// // nothing out of it (the goal is absorbing).
/// let theta = Vec4::new(0.5, -1.0, 0.0, 0.0);
/// assert_eq!(world.landing_reward(theta, 1, 5), -1.0);
/// assert_eq!(world.landing_reward(theta, 2, 3), 1.0);
/// assert_eq!(world.landing_reward(theta, 3, 3), 0.0);
/// # Ok::<(), betafit::Error>(())
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct World {
    width: u8,
    height: u8,
    goal: u16,
    horizon: u16,
    eps: f32,
    goal_reward: f32,
    colours: [u8; MAX_CELLS],
}

impl World {
    /// Validate a configuration.
    pub fn new(config: &WorldConfig<'_>) -> Result<Self, Error> {
        let (w, h) = (config.width, config.height);
        if w == 0 || h == 0 || w > MAX_WIDTH || h > MAX_HEIGHT {
            return Err(Error::GridSize {
                width: w,
                height: h,
            });
        }
        let cells = w * h;
        if config.colours.len() != cells {
            return Err(Error::ColourMapLength {
                expected: cells,
                got: config.colours.len(),
            });
        }
        let mut colours = [0u8; MAX_CELLS];
        for (cell, (&c, slot)) in config.colours.iter().zip(colours.iter_mut()).enumerate() {
            if c as usize >= COLOURS {
                return Err(Error::Colour { cell, colour: c });
            }
            *slot = c;
        }
        if config.goal >= cells {
            return Err(Error::GoalOutOfRange {
                goal: config.goal,
                cells,
            });
        }
        if !(config.eps.is_finite() && (0.0..=1.0).contains(&config.eps)) {
            return Err(Error::Noise);
        }
        if config.horizon == 0 || config.horizon > MAX_HORIZON {
            return Err(Error::Horizon {
                horizon: config.horizon,
            });
        }
        if !config.goal_reward.is_finite() {
            return Err(Error::NotFinite);
        }
        Ok(World {
            width: w as u8,
            height: h as u8,
            goal: config.goal as u16,
            horizon: config.horizon as u16,
            eps: config.eps,
            goal_reward: config.goal_reward,
            colours,
        })
    }

    /// The paper's world (MODEL.md §11) with the given 10 x 10 colour map:
    /// goal bottom-right, `eps = 0.1`, `T = 25`, `R_goal = 0`.
    pub fn paper(colours: &[u8; 100]) -> Self {
        // A 10 x 10 map with in-range colours cannot fail; out-of-range colours are
        // reduced modulo 4 so that this constructor is total.
        let mut c = [0u8; 100];
        for (d, s) in c.iter_mut().zip(colours) {
            *d = s % COLOURS as u8;
        }
        let mut colours_full = [0u8; MAX_CELLS];
        colours_full[..100].copy_from_slice(&c);
        World {
            width: 10,
            height: 10,
            goal: 99,
            horizon: 25,
            eps: 0.1,
            goal_reward: 0.0,
            colours: colours_full,
        }
    }

    /// Grid width.
    pub fn width(&self) -> usize {
        self.width as usize
    }
    /// Grid height.
    pub fn height(&self) -> usize {
        self.height as usize
    }
    /// Number of cells `S = W * H`.
    pub fn cells(&self) -> usize {
        self.width as usize * self.height as usize
    }
    /// The goal cell.
    pub fn goal(&self) -> usize {
        self.goal as usize
    }
    /// The horizon `T`.
    pub fn horizon(&self) -> usize {
        self.horizon as usize
    }
    /// Transition noise `eps`.
    pub fn eps(&self) -> f32 {
        self.eps
    }
    /// Reward for entering the goal.
    pub fn goal_reward(&self) -> f32 {
        self.goal_reward
    }
    /// The colour map, one entry per cell.
    pub fn colours(&self) -> &[u8] {
        // `cells() <= MAX_CELLS` for a validated world; `get` keeps this panic-free.
        self.colours.get(..self.cells()).unwrap_or(&self.colours)
    }
    /// Colour of a cell (0 for a cell outside the grid).
    pub fn colour(&self, cell: usize) -> usize {
        // Colours are validated to 0..4; the mask lets the compiler see it, so
        // that indexing a Vec4 by colour has no panic path.
        (self.colours.get(cell).copied().unwrap_or(0) & 3) as usize
    }

    /// The cell that a move in direction `dir` leads to from `cell`; a move off
    /// the grid stays put. `dir` is taken modulo 4.
    #[inline]
    pub fn step_cell(&self, cell: usize, dir: usize) -> usize {
        // A validated world has width >= 1; `max(1)` proves it to the compiler
        // (no division-by-zero panic path).
        let w = (self.width as usize).max(1);
        let h = self.height as usize;
        let (x, y) = (cell % w, cell / w);
        match dir & 3 {
            0 if y > 0 => cell - w,
            1 if y + 1 < h => cell + w,
            2 if x > 0 => cell - 1,
            3 if x + 1 < w => cell + 1,
            _ => cell,
        }
    }

    /// The four move destinations from `cell`, in action order. From the goal
    /// every move leads back to the goal (it is absorbing).
    #[inline]
    pub fn moves(&self, cell: usize) -> [usize; ACTIONS] {
        if cell == self.goal as usize {
            return [cell; ACTIONS];
        }
        [
            self.step_cell(cell, 0),
            self.step_cell(cell, 1),
            self.step_cell(cell, 2),
            self.step_cell(cell, 3),
        ]
    }

    /// The move destinations of every cell, for loops that visit all cells
    /// many times (no division per visit).
    pub fn move_table(&self) -> [[u16; ACTIONS]; MAX_CELLS] {
        let mut table = [[0u16; ACTIONS]; MAX_CELLS];
        for (cell, row) in table.iter_mut().enumerate().take(self.cells()) {
            *row = self.moves(cell).map(|n| n as u16);
        }
        table
    }

    /// Whether every action makes every move with a positive probability
    /// (`0 < eps < 1`, and `eps / 3` not rounded to 0): then every neighbour
    /// is a possible landing of every action.
    #[inline]
    pub(crate) fn every_move_possible(&self) -> bool {
        self.move_prob(0, 0) > 0.0 && self.move_prob(0, 1) > 0.0
    }

    /// Probability that action `a` results in move `b`.
    #[inline]
    pub fn move_prob(&self, a: usize, b: usize) -> f32 {
        if a == b {
            1.0 - self.eps
        } else {
            self.eps / 3.0
        }
    }

    /// The successors of `(cell, action)` with merged probabilities (§1).
    /// Out-of-range input is taken modulo the grid and the actions.
    pub fn successors(&self, cell: usize, action: usize) -> Successors {
        let cell = cell % self.cells();
        let mut out = Successors {
            cells: [0; ACTIONS],
            probs: [0.0; ACTIONS],
            len: 0,
        };
        for (b, next) in self.moves(cell).into_iter().enumerate() {
            let p = self.move_prob(action & 3, b);
            let n = out.len as usize;
            match out.cells[..n].iter().position(|&c| c as usize == next) {
                Some(i) => out.probs[i] += p,
                None => {
                    out.cells[n] = next as u16;
                    out.probs[n] = p;
                    out.len += 1;
                }
            }
        }
        out
    }

    /// Reward of the landing `from -> to` under weights `theta` (§2): 0 out of
    /// the goal, `R_goal` into the goal, else the colour weight of `to`.
    #[inline]
    pub fn landing_reward(&self, theta: Vec4, from: usize, to: usize) -> f32 {
        if from == self.goal as usize {
            0.0
        } else if to == self.goal as usize {
            self.goal_reward
        } else {
            theta[self.colour(to)]
        }
    }

    /// Check that a trajectory is one that this world can produce (§3).
    ///
    /// A branch-free pass over all steps accepts a valid trajectory (the
    /// common case, and every trajectory that reaches a kernel); anything it
    /// does not accept goes through the rule-by-rule check, which finds the
    /// first failing rule (length, every state in range, every action in
    /// range, then step by step: a step out of the goal, a landing that no
    /// move of positive probability leads to) and its error. With `eps = 0`
    /// only the intended move's landing is possible, with `eps = 1` only the
    /// other moves' landings.
    pub fn check(&self, traj: &Trajectory) -> Result<(), Error> {
        if self.plainly_valid(traj) {
            return Ok(());
        }
        self.check_rules(traj)
    }

    /// True only for a trajectory that [`World::check_rules`] accepts (a
    /// false negative costs the slow path, never a wrong answer), in a world
    /// where every move is possible ([`World::every_move_possible`]). Per step:
    /// the landing is the cell below or above (in range by the state test),
    /// the right or left neighbour in the same row (the cell is not in the
    /// last or first column, [`ColumnTest`]), or the cell itself at a wall
    /// (either column, or the first or last row by comparing with `w` and
    /// `S - w`). Flags combined without branches (a random walk's
    /// directions defeat branch prediction) and no division per step.
    fn plainly_valid(&self, traj: &Trajectory) -> bool {
        let cells = self.cells();
        let w = self.width as u16;
        if !(1..=16).contains(&w) || cells > 256 || !self.every_move_possible() {
            return false;
        }
        let goal = self.goal;
        let cells = cells as u16;
        let cols = ColumnTest::new(w);
        let len = traj.len();
        let mut bad = traj.states[0] >= cells;
        for ((&f, &t), &a) in traj
            .states()
            .iter()
            .zip(traj.states().iter().skip(1))
            .zip(traj.actions())
        {
            let (left_edge, right_edge) = cols.edges(f);
            let d = t.wrapping_sub(f);
            let vertical = (d == w) | (d == w.wrapping_neg());
            let right = (d == 1) & !right_edge;
            let left = (d == u16::MAX) & !left_edge;
            let wall = left_edge | right_edge | (f < w) | (f >= cells - w);
            let stay = (d == 0) & wall;
            let ok = (vertical | right | left | stay)
                & (f != goal)
                & (t < cells)
                & (usize::from(a) < ACTIONS);
            bad |= !ok;
        }
        len <= self.horizon() && !bad
    }

    /// [`World::check`] rule by rule, in the order of its errors.
    fn check_rules(&self, traj: &Trajectory) -> Result<(), Error> {
        let l = traj.len();
        if l > self.horizon() {
            return Err(Error::TrajectoryTooLong {
                transitions: l,
                horizon: self.horizon(),
            });
        }
        let cells = self.cells();
        for (index, &s) in traj.states().iter().enumerate() {
            if s as usize >= cells {
                return Err(Error::CellOutOfRange {
                    index,
                    cell: s as usize,
                });
            }
        }
        for (step, &a) in traj.actions().iter().enumerate() {
            if a as usize >= ACTIONS {
                return Err(Error::ActionOutOfRange { step, action: a });
            }
        }
        for step in 0..l {
            let (from, to, a) = traj.step(step);
            if from == self.goal() {
                return Err(Error::StepAfterGoal { step });
            }
            // A possible successor of (s_t, a_t): some move of positive
            // probability lands there (eps = 0 allows only the intended
            // one, eps = 1 every other one).
            let moves = self.moves(from);
            let possible =
                (0..ACTIONS).any(|b| moves.get(b) == Some(&to) && self.move_prob(a, b) > 0.0);
            if !possible {
                return Err(Error::ImpossibleTransition {
                    step,
                    from,
                    action: a as u8,
                    to,
                });
            }
        }
        Ok(())
    }

    /// Features of a trajectory with discount `gamma` (§2): the discounted count
    /// of landings on each colour, and the discounted goal flag. The trajectory
    /// must have passed [`World::check`].
    pub fn features(&self, traj: &Trajectory, gamma: f32) -> Features {
        if gamma == 1.0 {
            return self.counted_features(traj);
        }
        let mut phi = Vec4::ZERO;
        let mut goal = 0.0;
        let mut weight = 1.0;
        for step in 0..traj.len() {
            let (_, to, _) = traj.step(step);
            if to == self.goal() {
                goal += weight;
            } else {
                phi[self.colour(to)] += weight;
            }
            weight *= gamma;
        }
        Features { phi, goal }
    }

    /// [`World::features`] without discounting: every weight is exactly 1,
    /// so the float sums are the landing counts, which one register holds
    /// (12 bits per colour and the goal; at most `MAX_HORIZON` = 64 steps)
    /// with no read-modify-write of a lane per step. The same bits.
    fn counted_features(&self, traj: &Trajectory) -> Features {
        const FIELD: u32 = 12;
        let goal = self.goal();
        let mut counts = 0u64;
        for &to in traj.states().iter().skip(1) {
            let to = usize::from(to);
            let kind = if to == goal {
                4
            } else {
                self.colour(to) as u32
            };
            counts += 1u64 << (FIELD * kind);
        }
        // Through u32: a 12-bit count converts in one instruction on a
        // Cortex-M4 (u64 to f32 is a soft-float call there).
        let count = |k: u32| (((counts >> (FIELD * k)) & ((1 << FIELD) - 1)) as u32) as f32;
        Features {
            phi: Vec4::new(count(0), count(1), count(2), count(3)),
            goal: count(4),
        }
    }

    /// Features of every prefix `xi_{0:t}`, `t = 0..=L`, into `out` (the first
    /// `L + 1` entries). Returns the number written.
    pub fn prefix_features(
        &self,
        traj: &Trajectory,
        gamma: f32,
        out: &mut [Features],
    ) -> Result<usize, Error> {
        let n = traj.len() + 1;
        let out_len = out.len();
        let out = out.get_mut(..n).ok_or(Error::BufferTooSmall {
            buffer: "out",
            needed: n,
            got: out_len,
        })?;
        let mut acc = Features::ZERO;
        let mut weight = 1.0;
        let mut slots = out.iter_mut();
        if let Some(first) = slots.next() {
            *first = acc;
        }
        for (step, slot) in slots.enumerate() {
            let (_, to, _) = traj.step(step);
            if to == self.goal() {
                acc.goal += weight;
            } else {
                acc.phi[self.colour(to)] += weight;
            }
            weight *= gamma;
            *slot = acc;
        }
        Ok(n)
    }
}

/// Features of a trajectory: colour landing counts and the goal flag (§2).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Features {
    /// Landings on each colour (discounted when a discount was given).
    pub phi: Vec4,
    /// 1 if the trajectory entered the goal (discounted likewise), else 0.
    pub goal: f32,
}

impl Features {
    /// No landings.
    pub const ZERO: Features = Features {
        phi: Vec4::ZERO,
        goal: 0.0,
    };

    /// The return `theta . Phi + R_goal * k`.
    #[inline]
    pub fn ret(&self, theta: Vec4, goal_reward: f32) -> f32 {
        theta.dot(self.phi) + goal_reward * self.goal
    }

    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.phi.is_finite() && self.goal.is_finite()
    }
}

/// Whether a cell `s < 256` is in the first or last column of a grid `w`
/// wide (`1 <= w <= 16`) without a division: with `m = ceil(2^16 / w)`,
/// the low half `s m mod 2^16` is below `m` exactly when `w` divides `s`,
/// and at least `ceil((w - 1) 2^16 / w)` exactly when `s mod w = w - 1`
/// (Lemire, Kaser, Kurz 2019; checked for every `s` and `w` in the tests).
#[derive(Clone, Copy)]
struct ColumnTest {
    m: u16,
    last: u16,
    /// A 1-wide grid: every cell is in both columns.
    single: bool,
}

impl ColumnTest {
    fn new(w: u16) -> ColumnTest {
        let w32 = u32::from(w.max(1));
        ColumnTest {
            m: 65_536u32.div_ceil(w32) as u16,
            last: ((w32 - 1) * 65_536).div_ceil(w32) as u16,
            single: w <= 1,
        }
    }

    /// `(s mod w == 0, s mod w == w - 1)`.
    #[inline(always)]
    fn edges(&self, s: u16) -> (bool, bool) {
        let low = s.wrapping_mul(self.m);
        (
            (low < self.m) | self.single,
            (low >= self.last) | self.single,
        )
    }
}

/// A trajectory `(s_0, a_0, ..., s_L)` with `L <= MAX_HORIZON`, stored inline.
/// Its shape is checked on construction; whether a world can produce it is
/// checked by [`World::check`].
///
/// ```
/// use betafit::world::Action;
/// use betafit::{Trajectory, Vec4, World};
///
/// // The paper's 10 x 10 world, every cell red (colour 0) but cell 2 (blue).
/// let mut colours = [0u8; 100];
/// colours[2] = 1;
/// let world = World::paper(&colours);
///
/// // Two steps right from cell 0, built step by step or all at once.
/// let mut walk = Trajectory::at(0);
/// walk.push(Action::Right as u8, 1)?;
/// walk.push(Action::Right as u8, 2)?;
/// assert_eq!(walk, Trajectory::new(&[0, 1, 2], &[3, 3])?);
/// assert_eq!(walk.len(), 2);
/// assert_eq!(walk.step(1), (1, 2, Action::Right as usize)); // (s_1, s_2, a_1)
///
/// // The world can produce it; its features count the landings per colour.
/// world.check(&walk)?;
/// let f = world.features(&walk, 1.0);
/// assert_eq!((f.phi, f.goal), (Vec4::new(1.0, 1.0, 0.0, 0.0), 0.0));
///
/// // A jump over a cell is no move of this world.
/// assert!(world.check(&Trajectory::new(&[0, 2], &[3])?).is_err());
/// # Ok::<(), betafit::Error>(())
/// ```
#[derive(Clone, Copy, Debug)]
pub struct Trajectory {
    states: [u16; MAX_HORIZON + 1],
    actions: [u8; MAX_HORIZON],
    len: u8,
}

impl Trajectory {
    /// A trajectory of no transitions, at `start`.
    pub const fn at(start: u16) -> Self {
        let mut states = [0u16; MAX_HORIZON + 1];
        states[0] = start;
        Trajectory {
            states,
            actions: [0; MAX_HORIZON],
            len: 0,
        }
    }

    /// A trajectory from its states (`L + 1`) and actions (`L`).
    pub fn new(states: &[u16], actions: &[u8]) -> Result<Self, Error> {
        if states.is_empty() || states.len() != actions.len() + 1 {
            return Err(Error::TrajectoryShape {
                states: states.len(),
                actions: actions.len(),
            });
        }
        if actions.len() > MAX_HORIZON {
            return Err(Error::TrajectoryTooLong {
                transitions: actions.len(),
                horizon: MAX_HORIZON,
            });
        }
        let mut t = Trajectory::at(states[0]);
        t.states[..states.len()].copy_from_slice(states);
        t.actions[..actions.len()].copy_from_slice(actions);
        t.len = actions.len() as u8;
        Ok(t)
    }

    /// Append a transition; fails when the trajectory is full.
    pub fn push(&mut self, action: u8, next: u16) -> Result<(), Error> {
        let l = self.len as usize;
        if l >= MAX_HORIZON {
            return Err(Error::Capacity { max: MAX_HORIZON });
        }
        self.actions[l] = action;
        self.states[l + 1] = next;
        self.len += 1;
        Ok(())
    }

    /// Number of transitions `L`.
    pub fn len(&self) -> usize {
        self.len as usize
    }
    /// True when there is no transition.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// The states `s_0 .. s_L`.
    pub fn states(&self) -> &[u16] {
        // `len <= MAX_HORIZON` by construction; `min` shows it to the compiler.
        &self.states[..(self.len as usize).min(MAX_HORIZON) + 1]
    }
    /// The actions `a_0 .. a_{L-1}`.
    pub fn actions(&self) -> &[u8] {
        &self.actions[..(self.len as usize).min(MAX_HORIZON)]
    }
    /// The start cell.
    pub fn start(&self) -> usize {
        self.states[0] as usize
    }
    /// Step `t` as `(s_t, s_{t+1}, a_t)`; `t` is taken modulo the capacity.
    #[inline]
    pub fn step(&self, t: usize) -> (usize, usize, usize) {
        let t = t % MAX_HORIZON;
        (
            self.states[t] as usize,
            self.states[t + 1] as usize,
            self.actions[t] as usize,
        )
    }
    /// The first `t` transitions (clipped to the length).
    pub fn prefix(&self, t: usize) -> Trajectory {
        let mut p = *self;
        p.len = t.min(self.len as usize) as u8;
        p
    }
}

impl PartialEq for Trajectory {
    fn eq(&self, other: &Self) -> bool {
        self.states() == other.states() && self.actions() == other.actions()
    }
}

impl Eq for Trajectory {}

/// A random colour map from a seed (a convenience, not part of the contract).
pub fn random_colours(seed: u64, out: &mut [u8]) {
    let mut rng = crate::rng::SplitMix64::new(seed);
    for c in out.iter_mut() {
        *c = (rand_core::RngCore::next_u32(&mut rng) % COLOURS as u32) as u8;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undiscounted_features_are_the_landing_counts_of_the_discounted_sum() {
        // Lengths 0..=64 (the counter's fields must not spill), landings on
        // every colour and the goal; against the discounted path's f32 sum
        // with gamma = 1 (prefix_features' last entry) and a direct count.
        let mut colours = [0u8; 100];
        random_colours(3, &mut colours);
        let world = World::paper(&colours);
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) as u16
        };
        let mut prefix = [Features::ZERO; MAX_HORIZON + 1];
        for len in 0..=MAX_HORIZON {
            let states: std::vec::Vec<u16> = (0..=len).map(|_| next() % 100).collect();
            let actions = std::vec![0u8; len];
            let t = Trajectory::new(&states, &actions).unwrap();
            let got = world.features(&t, 1.0);
            let n = world.prefix_features(&t, 1.0, &mut prefix).unwrap();
            assert_eq!(n, len + 1);
            let summed = prefix[len];
            assert_eq!(got.phi.to_array(), summed.phi.to_array(), "len {len}");
            assert_eq!(got.goal.to_bits(), summed.goal.to_bits(), "len {len}");
            let mut count = [0.0f32; 5];
            for &s in &states[1..] {
                let k = if usize::from(s) == world.goal() {
                    4
                } else {
                    usize::from(colours[usize::from(s)] & 3)
                };
                count[k] += 1.0;
            }
            assert_eq!(got.phi.to_array(), [count[0], count[1], count[2], count[3]]);
            assert_eq!(got.goal, count[4]);
        }
    }

    /// `check` (and its fast path) against `moves(from).contains(&to)` for every
    /// pair of cells, on grids of every shape up to 4 x 4 (1-wide and 1-high
    /// ones included) and every goal, with the column and row tracked over a
    /// preceding valid step.
    #[test]
    fn check_accepts_exactly_the_landings_that_moves_lists() {
        for (w, h) in (1..=4).flat_map(|w| (1..=4).map(move |h| (w, h))) {
            let colours = [0u8; 16];
            for goal in 0..w * h {
                let world = World::new(&WorldConfig {
                    width: w,
                    height: h,
                    colours: &colours[..w * h],
                    goal,
                    eps: 0.1,
                    horizon: 3,
                    goal_reward: 0.0,
                })
                .unwrap();
                for s0 in (0..w * h).filter(|&s| s != goal) {
                    for from in world.moves(s0) {
                        for to in 0..w * h {
                            let t = Trajectory::new(&[s0 as u16, from as u16, to as u16], &[0, 1])
                                .unwrap();
                            let want = if from == goal {
                                Err(Error::StepAfterGoal { step: 1 })
                            } else if world.moves(from).contains(&to) {
                                Ok(())
                            } else {
                                Err(Error::ImpossibleTransition {
                                    step: 1,
                                    from,
                                    action: 1,
                                    to,
                                })
                            };
                            assert_eq!(world.check(&t), want, "{w}x{h} {s0}->{from}->{to}");
                            // Valid ones take the fast path.
                            assert_eq!(world.plainly_valid(&t), want.is_ok());
                        }
                    }
                }
            }
        }
    }

    /// A landing is accepted exactly when the action reaches it with a
    /// positive probability (the merged probabilities of
    /// [`World::successors`]), for the noise levels where some moves have
    /// none: eps = 0 (only the intended move), eps = 1 (only the others) and
    /// an eps whose third rounds to 0, besides 0.1 and 3/4.
    #[test]
    fn check_accepts_exactly_the_landings_of_positive_probability() {
        let colours = [0u8; 16];
        for eps in [0.1f32, 0.0, 0.75, 1.0, 1e-45] {
            for (w, h) in (1..=4).flat_map(|w| (1..=4).map(move |h| (w, h))) {
                let goal = w * h - 1;
                let world = World::new(&WorldConfig {
                    width: w,
                    height: h,
                    colours: &colours[..w * h],
                    goal,
                    eps,
                    horizon: 3,
                    goal_reward: 0.0,
                })
                .unwrap();
                for s0 in (0..w * h).filter(|&s| s != goal) {
                    for a in 0..ACTIONS {
                        let reach = world.successors(s0, a);
                        for to in 0..w * h {
                            let t = Trajectory::new(&[s0 as u16, to as u16], &[a as u8]).unwrap();
                            let possible = reach.iter().any(|(c, p)| c == to && p > 0.0);
                            let got = world.check(&t);
                            assert_eq!(got.is_ok(), possible, "eps {eps} {w}x{h} {s0} {a} {to}");
                            if world.plainly_valid(&t) {
                                assert!(possible, "fast path: eps {eps} {w}x{h} {s0} {a} {to}");
                            }
                        }
                    }
                }
            }
        }
        // A 3 x 1 line, Right from cell 0: at eps = 0 it lands on 1 only; at
        // eps = 1 never on 1, and on 0 (the other three moves hit walls).
        let line = |eps| {
            World::new(&WorldConfig {
                width: 3,
                height: 1,
                colours: &colours[..3],
                goal: 2,
                eps,
                horizon: 3,
                goal_reward: 0.0,
            })
            .unwrap()
        };
        let step = |to: u16| Trajectory::new(&[0, to], &[3]).unwrap();
        assert!(line(0.0).check(&step(1)).is_ok());
        assert!(line(0.0).check(&step(0)).is_err());
        assert!(line(1.0).check(&step(1)).is_err());
        assert!(line(1.0).check(&step(0)).is_ok());
    }

    /// The fast path over whole trajectories (every length up to the
    /// capacity, so every chunk and the masked tail): random walks of the
    /// dynamics pass it, and a walk with one step replaced by a random cell
    /// passes it exactly when the rule-by-rule check accepts it.
    #[test]
    fn fast_path_agrees_with_the_rules_on_long_walks() {
        use rand_core::RngCore;
        let mut rng = crate::rng::SplitMix64::new(7);
        for (w, h) in [(1, 9), (2, 3), (5, 4), (10, 10), (16, 16)] {
            let colours = [0u8; 256];
            let world = World::new(&WorldConfig {
                width: w,
                height: h,
                colours: &colours[..w * h],
                goal: w * h - 1,
                eps: 0.1,
                horizon: MAX_HORIZON,
                goal_reward: 0.0,
            })
            .unwrap();
            for _ in 0..400 {
                let len = (rng.next_u32() as usize) % (MAX_HORIZON + 1);
                let mut states = [0u16; MAX_HORIZON + 1];
                let mut actions = [0u8; MAX_HORIZON];
                states[0] = (rng.next_u32() as usize % (w * h - 1)) as u16;
                let mut n = 0;
                while n < len && usize::from(states[n]) != world.goal() {
                    let moves = world.moves(usize::from(states[n]));
                    actions[n] = (rng.next_u32() % 4) as u8;
                    states[n + 1] = moves[(rng.next_u32() % 4) as usize] as u16;
                    n += 1;
                }
                let walk = Trajectory::new(&states[..=n], &actions[..n]).unwrap();
                assert!(world.plainly_valid(&walk), "{w}x{h} {walk:?}");
                assert_eq!(world.check(&walk), Ok(()));
                if n == 0 {
                    continue;
                }
                let k = 1 + rng.next_u32() as usize % n;
                states[k] = (rng.next_u32() as usize % (w * h)) as u16;
                let Ok(bent) = Trajectory::new(&states[..=n], &actions[..n]) else {
                    continue;
                };
                // Cut before the bent step: the stale tail is masked off.
                let cut = bent.prefix(k - 1);
                assert!(world.plainly_valid(&cut), "{w}x{h} {cut:?}");
                let rules = world.check_rules(&bent);
                assert_eq!(world.check(&bent), rules);
                if world.plainly_valid(&bent) {
                    assert_eq!(rules, Ok(()), "{w}x{h} {bent:?}");
                }
            }
        }
    }

    /// The division-free column test against `%` for every cell below 256
    /// and every width 1..=16.
    #[test]
    fn column_test_equals_the_remainder_for_every_cell_and_width() {
        for w in 1u16..=16 {
            let cols = ColumnTest::new(w);
            for s in 0u16..256 {
                assert_eq!(cols.edges(s), (s % w == 0, s % w == w - 1), "w {w} s {s}");
            }
        }
    }

    fn open_world(w: usize, h: usize, goal: usize, horizon: usize) -> World {
        let colours = [0u8; 256];
        World::new(&WorldConfig {
            width: w,
            height: h,
            colours: &colours[..w * h],
            goal,
            eps: 0.1,
            horizon,
            goal_reward: 0.0,
        })
        .unwrap()
    }

    /// Single steps on every grid shape up to 16 x 16 with four goals, from
    /// and to every cell, a few beyond the grid and the u16 extremes, with
    /// actions in and out of range: the fast path accepts only what the
    /// rules accept, and `check` is the rules' answer (also for L = 0).
    #[test]
    fn fast_path_accepts_only_valid_single_steps_on_every_shape() {
        for w in 1..=16usize {
            for h in 1..=16usize {
                let cells = w * h;
                let mut goals = std::vec![0, cells - 1, cells / 2, w.min(cells - 1)];
                goals.sort_unstable();
                goals.dedup();
                let mut vals: std::vec::Vec<u16> = (0..=(cells as u16 + 17)).collect();
                vals.extend([255, 256, 257, 511, 4096, 32767, 32768, 65519, 65534, 65535]);
                for &goal in &goals {
                    let world = open_world(w, h, goal, 1);
                    for &f in &vals {
                        let still = Trajectory::new(&[f], &[]).unwrap();
                        assert_eq!(world.check(&still), world.check_rules(&still));
                        for &t in &vals {
                            for a in [0u8, 3, 4, 255] {
                                let tr = Trajectory::new(&[f, t], &[a]).unwrap();
                                let rules = world.check_rules(&tr);
                                if world.plainly_valid(&tr) {
                                    assert_eq!(rules, Ok(()), "{w}x{h} goal {goal} {f}->{t} a{a}");
                                }
                                assert_eq!(world.check(&tr), rules);
                            }
                        }
                    }
                }
            }
        }
    }

    /// Random walks of every length up to the capacity on every shape, at
    /// several horizons and a random goal, with occasional corruption (a
    /// cell out of range or off by one, a bad action, a stay): the fast
    /// path accepts only what the rules accept.
    #[test]
    fn fast_path_accepts_only_valid_walks_on_every_shape() {
        use rand_core::RngCore;
        let mut rng = crate::rng::SplitMix64::new(99);
        for w in 1..=16usize {
            for h in 1..=16usize {
                let cells = w * h;
                for horizon in [1usize, 2, 7, 31, 64] {
                    let goal = (rng.next_u32() as usize) % cells;
                    let world = open_world(w, h, goal, horizon);
                    for _ in 0..100 {
                        let len = (rng.next_u32() as usize) % (MAX_HORIZON + 1);
                        let mut st = std::vec![0u16; len + 1];
                        let mut ac = std::vec![0u8; len];
                        st[0] = (rng.next_u32() as usize % cells) as u16;
                        for n in 0..len {
                            let mv = world.moves((st[n] as usize).min(cells - 1));
                            ac[n] = (rng.next_u32() % 4) as u8;
                            st[n + 1] = mv[(rng.next_u32() % 4) as usize] as u16;
                            match rng.next_u32() % 200 {
                                0 => st[n + 1] = (rng.next_u32() % 300) as u16,
                                1 => st[n + 1] = rng.next_u32() as u16,
                                2 => ac[n] = rng.next_u32() as u8,
                                3 => st[n + 1] = st[n].wrapping_add(1),
                                4 => st[n + 1] = st[n].wrapping_sub(1),
                                5 => st[n + 1] = st[n],
                                _ => {}
                            }
                        }
                        let tr = Trajectory::new(&st, &ac).unwrap();
                        let rules = world.check_rules(&tr);
                        if world.plainly_valid(&tr) {
                            assert_eq!(rules, Ok(()), "{w}x{h} goal {goal} T {horizon} {st:?}");
                        }
                        assert_eq!(world.check(&tr), rules);
                    }
                }
            }
        }
    }
}
