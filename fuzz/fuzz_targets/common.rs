//! Shared by the fuzz targets: a byte reader, walks, a small learner and a
//! simulated person.
#![allow(dead_code)]

use betafit_ffi::*;

/// Reads values from the fuzzer's bytes; zeros once they run out.
pub struct Bytes<'a>(pub &'a [u8]);

impl Bytes<'_> {
    pub fn u8(&mut self) -> u8 {
        let (b, rest) = self.0.split_first().map_or((0, &[][..]), |(b, r)| (*b, r));
        self.0 = rest;
        b
    }
    pub fn u16(&mut self) -> u16 {
        u16::from_le_bytes([self.u8(), self.u8()])
    }
    pub fn u32(&mut self) -> u32 {
        u32::from_le_bytes([self.u8(), self.u8(), self.u8(), self.u8()])
    }
    pub fn f32(&mut self) -> f32 {
        // Half the time a small value, half the time any bit pattern.
        let bits = self.u32();
        if bits & 1 == 0 {
            (bits >> 8) as f32 / 65536.0 - 128.0
        } else {
            f32::from_bits(bits)
        }
    }
    /// A value in [0, 1] most of the time (any bit pattern otherwise).
    pub fn unit(&mut self) -> f32 {
        if self.u8() < 240 {
            f32::from(self.u8()) / 255.0
        } else {
            self.f32()
        }
    }
    pub fn take(&mut self, n: usize) -> &[u8] {
        let n = n.min(self.0.len());
        let (a, b) = self.0.split_at(n);
        self.0 = b;
        a
    }
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

/// A 4 x 4 world and a 32-hypothesis learner on it, heap-pinned.
pub struct Rig {
    pub world: Box<bf_world>,
    pub learner: Box<bf_learner>,
    pub storage: Vec<u64>,
}

pub const N: usize = 32;

impl Rig {
    pub fn new(colour_seed: u64, horizon: u32) -> Rig {
        let mut colours = [0u8; 16];
        // SAFETY: all pointers are live locals or boxes for the duration of each call.
        unsafe {
            bf_colours_random(colour_seed, colours.as_mut_ptr(), 16);
            let cfg = bf_world_config {
                width: 4,
                height: 4,
                colours: colours.as_ptr(),
                n_colours: 16,
                goal: 15,
                eps: 0.1,
                horizon,
                goal_reward: 0.0,
            };
            let mut world: Box<bf_world> = Box::new(std::mem::zeroed());
            assert_eq!(bf_world_init(&mut *world, &cfg), bf_status::Ok);
            let mut storage = vec![0u64; 1024];
            let mut learner: Box<bf_learner> = Box::new(std::mem::zeroed());
            let s = bf_learner_init(&mut *learner, &*world, N, storage.as_mut_ptr().cast(), 8192);
            assert_eq!(s, bf_status::Ok);
            Rig {
                world,
                learner,
                storage,
            }
        }
    }

    /// The learner's words and storage: everything a failed call must leave alone.
    pub fn snapshot(&self) -> (Vec<u64>, Vec<u64>) {
        // SAFETY: a bf_learner is BF_LEARNER_WORDS u64 words.
        let w = unsafe {
            std::slice::from_raw_parts(
                (&*self.learner as *const bf_learner).cast::<u64>(),
                BF_LEARNER_WORDS,
            )
        };
        (w.to_vec(), self.storage.clone())
    }

    /// Panics (a fuzzer finding) if the posterior holds a NaN or +inf.
    pub fn assert_finite(&self) {
        let mut w = [0.0f32; N];
        // SAFETY: live learner, N floats.
        let s = unsafe { bf_learner_log_weights(&*self.learner, w.as_mut_ptr(), N) };
        assert_eq!(s, bf_status::Ok);
        assert!(
            w.iter().all(|x| !x.is_nan() && *x != f32::INFINITY),
            "{w:?}"
        );
        let mut sum = bf_summary::default();
        // SAFETY: as above.
        assert_eq!(
            unsafe { bf_learner_summary(&*self.learner, &mut sum) },
            bf_status::Ok
        );
        assert!(sum.entropy.is_finite() && sum.mean.iter().all(|m| m.is_finite()));
    }
}

/// A trajectory read from the bytes: mostly cells in range, lengths as given.
pub fn walk(b: &mut Bytes<'_>, cells: &mut [u16; 70], actions: &mut [u8; 70]) -> bf_trajectory {
    let l = (b.u8() % 24) as usize;
    let mut cell = 0u16;
    for (t, c) in cells.iter_mut().enumerate().take(l + 1) {
        let r = b.u8();
        *c = if t == 0 {
            (r % 16) as u16
        } else if r < 230 {
            cell_step(cell, r)
        } else {
            b.u16()
        };
        cell = *c;
        if t < l {
            actions[t] = if b.u8() < 240 { r % 4 } else { b.u8() };
        }
    }
    let n_actions = if b.u8() < 250 {
        l
    } else {
        (b.u8() % 70) as usize
    };
    bf_trajectory {
        cells: cells.as_ptr(),
        n_cells: l + 1,
        actions: actions.as_ptr(),
        n_actions: n_actions.min(69),
    }
}

fn cell_step(cell: u16, r: u8) -> u16 {
    let (x, y) = (cell % 4, cell / 4);
    match r % 4 {
        0 if y > 0 => cell - 4,
        1 if y < 3 => cell + 4,
        2 if x > 0 => cell - 1,
        3 if x < 3 => cell + 1,
        _ => cell,
    }
}

/// A simulated person on a rig's world, whose every call is checked: a
/// failed call leaves it unchanged, an answer is in range and a
/// demonstration passes `bf_world_check`.
pub struct Person {
    p: Box<bf_person>,
    scratch: Vec<f32>,
    horizon: usize,
}

impl Person {
    /// Reward and betas from the bytes (a default person when they are refused).
    pub fn new(world: &bf_world, b: &mut Bytes<'_>) -> Person {
        let theta = bf_reward {
            w: [b.f32(), b.f32(), b.f32(), b.f32()],
        };
        let betas = [b.f32().abs(), b.f32().abs(), b.f32().abs(), b.f32().abs()];
        let seed = u64::from(b.u32());
        // SAFETY: zeroed is a valid (uninitialised) person; live pointers.
        unsafe {
            let mut p: Box<bf_person> = Box::new(std::mem::zeroed());
            if bf_person_init(&mut *p, world, theta, betas.as_ptr(), 4, seed) != bf_status::Ok {
                assert_eq!(
                    words(&*p),
                    vec![0u64; BF_PERSON_WORDS],
                    "a failed init wrote"
                );
                let ok = bf_reward {
                    w: [1.0, -1.0, 0.5, 0.0],
                };
                let s = bf_person_init(&mut *p, world, ok, [1.0f32; 4].as_ptr(), 4, seed);
                assert_eq!(s, bf_status::Ok);
            }
            let mut need = 0;
            assert_eq!(bf_person_scratch_len(world, &mut need), bf_status::Ok);
            let mut info = bf_world_info::default();
            assert_eq!(bf_world_get_info(world, &mut info), bf_status::Ok);
            Person {
                p,
                scratch: vec![0.0; need],
                horizon: info.horizon as usize,
            }
        }
    }

    fn guard<T>(&mut self, f: impl FnOnce(*mut bf_person) -> (bf_status, T)) -> Option<T> {
        let before = words(&*self.p);
        let (s, v) = f(&mut *self.p);
        if s == bf_status::Ok {
            Some(v)
        } else {
            assert_eq!(
                words(&*self.p),
                before,
                "failed person call ({s:?}) changed it"
            );
            None
        }
    }

    pub fn set_bias(&mut self, gamma: f32, kind: u32, param: f32) -> Option<()> {
        // SAFETY: a live person.
        self.guard(|p| (unsafe { bf_person_set_bias(p, gamma, kind, param) }, ()))
    }

    /// A demonstration from `start`, checked against the world.
    pub fn demonstrate(&mut self, world: &bf_world, start: usize) -> Option<(Vec<u16>, Vec<u8>)> {
        let t = self.horizon;
        let mut cells = vec![u16::MAX; t + 1];
        let mut acts = vec![u8::MAX; t];
        let (sp, sl) = (self.scratch.as_mut_ptr(), self.scratch.len());
        let n = self.guard(|p| {
            let mut n = usize::MAX;
            // SAFETY: live buffers of the given lengths.
            let s = unsafe {
                bf_person_demonstrate(
                    p,
                    // A start beyond every cell stays beyond them (BF_MAX_CELLS < 65535).
                    bf_cell::try_from(start).unwrap_or(bf_cell::MAX),
                    sp,
                    sl,
                    cells.as_mut_ptr(),
                    t + 1,
                    acts.as_mut_ptr(),
                    t,
                    &mut n,
                )
            };
            (s, n)
        });
        let Some(n) = n else {
            assert!(cells.iter().all(|&c| c == u16::MAX) && acts.iter().all(|&a| a == u8::MAX));
            return None;
        };
        assert!(n <= t);
        cells.truncate(n + 1);
        acts.truncate(n);
        let tr = bf_trajectory {
            cells: cells.as_ptr(),
            n_cells: n + 1,
            actions: acts.as_ptr(),
            n_actions: n,
        };
        // SAFETY: live arrays.
        assert_eq!(
            unsafe { bf_world_check(world, &tr) },
            bf_status::Ok,
            "{cells:?} {acts:?}"
        );
        Some((cells, acts))
    }

    pub fn compare(&mut self, a: &bf_trajectory, b: &bf_trajectory) -> Option<u32> {
        let v = self.guard(|p| {
            let mut pref = 7;
            // SAFETY: live trajectories and output.
            (unsafe { bf_person_compare(p, a, b, &mut pref) }, pref)
        })?;
        assert!(v == BF_PREFER_A || v == BF_PREFER_B);
        Some(v)
    }

    pub fn estop(&mut self, t: &bf_trajectory) -> Option<usize> {
        let v = self.guard(|p| {
            let mut stop = usize::MAX;
            // SAFETY: a live trajectory and output.
            (unsafe { bf_person_estop(p, t, &mut stop) }, stop)
        })?;
        assert!(v <= t.n_actions);
        Some(v)
    }
}

fn words<T>(x: &T) -> Vec<u64> {
    // SAFETY: every bf_ object is a whole number of u64 words.
    unsafe {
        std::slice::from_raw_parts((x as *const T).cast::<u64>(), std::mem::size_of::<T>() / 8)
    }
    .to_vec()
}
