//! Arbitrary bytes as a learner image: refused (with the learner untouched)
//! unless they are an intact image of this learner's configuration, which
//! then loads to a finite posterior. Seeds a real image half of the time and
//! mutates it, so that the fuzzer reaches past the CRC check.
#![no_main]

use betafit_ffi::*;
use libfuzzer_sys::fuzz_target;

mod common;
use common::{Rig, N};

fuzz_target!(|data: &[u8]| {
    let mut rig = Rig::new(5, 8);
    let l: *mut bf_learner = &mut *rig.learner;
    let mut image = vec![0u8; 60 + 4 * N];
    let mut len = 0;
    // SAFETY: live boxes and vectors, valid for their lengths.
    unsafe {
        let opts = [
            bf_features {
                phi: [1.0, 0.0, 0.0, 0.0],
                goal: 0.0,
            },
            bf_features::default(),
        ];
        assert_eq!(
            bf_learner_observe_choice(l, opts.as_ptr(), 2, 0),
            bf_status::Ok
        );
        assert_eq!(
            bf_learner_save(l, image.as_mut_ptr(), image.len(), &mut len),
            bf_status::Ok
        );
    }
    let candidate: Vec<u8> = match data.split_first() {
        // Mode 0: the fuzzer's bytes XORed onto a real image.
        Some((0, rest)) => image
            .iter()
            .zip(rest.iter().chain(std::iter::repeat(&0)))
            .map(|(a, b)| a ^ b)
            .collect(),
        _ => data.to_vec(),
    };
    let before = rig.snapshot();
    // SAFETY: as above.
    let s = unsafe { bf_learner_load(l, candidate.as_ptr(), candidate.len()) };
    if candidate == image {
        assert_eq!(s, bf_status::Ok);
    } else if s != bf_status::Ok {
        assert_eq!(rig.snapshot(), before);
    } else {
        // Only an intact image of the same configuration may load: any other
        // success means the fuzzer forged a CRC-32 (possible in principle) and
        // then every field must still be valid.
        rig.assert_finite();
    }
});
