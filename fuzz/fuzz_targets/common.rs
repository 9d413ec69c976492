//! Shared by the fuzz targets: a byte reader and a small learner.
#![allow(dead_code)]

use betafit::ffi::*;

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
