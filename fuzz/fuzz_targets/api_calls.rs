//! Arbitrary call sequences through the C API with arbitrary values: no
//! crash, no NaN in the posterior, and a failed call changes nothing; a
//! simulated person under any bias answers questions that the learner observes.
#![no_main]

use betafit_ffi::*;
use libfuzzer_sys::fuzz_target;

mod common;
use common::{walk, Bytes, Person, Rig, N};

fuzz_target!(|data: &[u8]| {
    let mut b = Bytes(data);
    let mut rig = Rig::new(u64::from(b.u8()), 1 + u32::from(b.u8() % 24));
    let mut person = Person::new(&rig.world, &mut b);
    let mut image = vec![0u8; 60 + 4 * N];
    let mut image_len = 0usize;
    let (mut c1, mut a1, mut c2, mut a2) = ([0u16; 70], [0u8; 70], [0u16; 70], [0u8; 70]);
    while !b.is_empty() {
        let before = rig.snapshot();
        let l: *mut bf_learner = &mut *rig.learner;
        // SAFETY: every pointer is to a live local or box, valid for its length.
        let status = unsafe {
            match b.u8() % 12 {
                0 => bf_learner_set_beta(l, b.u32() % 5, b.f32()),
                1 => bf_learner_observe_demonstration(l, &walk(&mut b, &mut c1, &mut a1)),
                2 => {
                    let x = walk(&mut b, &mut c1, &mut a1);
                    let y = walk(&mut b, &mut c2, &mut a2);
                    bf_learner_observe_comparison(l, &x, &y, b.u32() % 3)
                }
                3 => {
                    let x = walk(&mut b, &mut c1, &mut a1);
                    bf_learner_observe_estop(l, &x, (b.u8() % 30) as usize)
                }
                4 => {
                    let n = (b.u8() % 70) as usize;
                    let opts: Vec<bf_features> = (0..n)
                        .map(|_| bf_features {
                            phi: [b.f32(), b.f32(), b.f32(), b.f32()],
                            goal: b.f32(),
                        })
                        .collect();
                    bf_learner_observe_choice(l, opts.as_ptr(), n, (b.u8() % 70) as usize)
                }
                5 => {
                    let w: Vec<f32> = (0..N).map(|_| b.f32()).collect();
                    bf_learner_set_log_weights(l, w.as_ptr(), w.len())
                }
                6 => bf_learner_save(l, image.as_mut_ptr(), image.len(), &mut image_len),
                7 => {
                    let mut img = image[..image_len].to_vec();
                    let i = b.u16() as usize;
                    let x = b.u8();
                    if let Some(v) = img.get_mut(i) {
                        *v ^= x;
                    }
                    let s = bf_learner_load(l, img.as_ptr(), img.len());
                    if x != 0 && i < img.len() {
                        assert_ne!(s, bf_status::Ok, "a changed image loaded");
                    }
                    s
                }
                8 => bf_learner_reset(l),
                9 => {
                    // Selection and candidate generation never change the learner.
                    let starts: Vec<u16> =
                        (0..b.u8() % 5).map(|_| u16::from(b.u8() % 20)).collect();
                    let (m, seed, short) = (
                        (b.u8() % 4) as usize,
                        u64::from(b.u32()),
                        (b.u8() % 3) as usize,
                    );
                    let mut need = 0;
                    let _ = bf_learner_demo_selection_scratch_size(l, starts.len(), m, &mut need);
                    let mut scratch = vec![0u64; need.div_ceil(8) + 1];
                    let mut eigs = vec![bf_demo_eig::default(); starts.len()];
                    let mut sel = bf_selection::default();
                    let s = bf_learner_select_demonstration(
                        l,
                        starts.as_ptr(),
                        starts.len(),
                        m,
                        seed,
                        scratch.as_mut_ptr().cast(),
                        need.saturating_sub(8 * short),
                        eigs.as_mut_ptr(),
                        eigs.len(),
                        &mut sel,
                    );
                    if s == bf_status::Ok {
                        assert!(eigs.iter().all(|e| e.eig.is_finite() && e.eig > -1e-4));
                    }
                    assert_eq!(rig.snapshot(), before, "selection changed the learner");
                    let k = (b.u8() % 4) as usize;
                    let (beta, start) = (b.f32(), (b.u32() % 20) as bf_cell);
                    let _ = bf_learner_generate_scratch_size(l, k, &mut need);
                    let mut scratch = vec![0u64; need.div_ceil(8) + 1];
                    let (mut cells, mut acts, mut lens) =
                        (vec![0u16; 65 * k], vec![0u8; 64 * k], vec![0usize; k]);
                    let _ = bf_learner_generate_trajectories(
                        l,
                        beta,
                        start,
                        seed,
                        scratch.as_mut_ptr().cast(),
                        need,
                        cells.as_mut_ptr(),
                        cells.len(),
                        acts.as_mut_ptr(),
                        acts.len(),
                        lens.as_mut_ptr(),
                        k,
                    );
                    assert_eq!(rig.snapshot(), before, "generation changed the learner");
                    s
                }
                10 => {
                    // The simulated person, under any bias, answers a question
                    // and the learner observes the answer.
                    let gamma = b.unit();
                    let kind = u32::from(b.u8() % 4);
                    let param = if b.u8() < 200 {
                        2.0 * b.unit() - 1.0
                    } else {
                        b.f32()
                    };
                    let _ = person.set_bias(gamma, kind, param);
                    match b.u8() % 3 {
                        0 => match person.demonstrate(&rig.world, (b.u8() % 20) as usize) {
                            Some((cells, acts)) => {
                                let t = bf_trajectory {
                                    cells: cells.as_ptr(),
                                    n_cells: cells.len(),
                                    actions: acts.as_ptr(),
                                    n_actions: acts.len(),
                                };
                                bf_learner_observe_demonstration(l, &t)
                            }
                            None => bf_status::Parameter,
                        },
                        1 => {
                            let x = walk(&mut b, &mut c1, &mut a1);
                            let y = walk(&mut b, &mut c2, &mut a2);
                            match person.compare(&x, &y) {
                                Some(p) => bf_learner_observe_comparison(l, &x, &y, p),
                                None => bf_status::Parameter,
                            }
                        }
                        _ => {
                            let x = walk(&mut b, &mut c1, &mut a1);
                            match person.estop(&x) {
                                Some(stop) => bf_learner_observe_estop(l, &x, stop),
                                None => bf_status::Parameter,
                            }
                        }
                    }
                }
                _ => {
                    let mut r = bf_regret::default();
                    let star = bf_reward {
                        w: [b.f32(), b.f32(), b.f32(), b.f32()],
                    };
                    let s = bf_learner_regret(l, star, bf_cell::from(b.u8() % 20), &mut r);
                    if s == bf_status::Ok {
                        assert!(
                            r.r_true.is_finite() && r.r_hat.is_finite() && r.normalised.is_finite()
                        );
                        // The workspace is scratch: only it may change.
                        return_ok_ignoring_workspace(&rig, &before);
                        continue;
                    }
                    s
                }
            }
        };
        if status != bf_status::Ok {
            assert_eq!(
                rig.snapshot(),
                before,
                "failed call ({status:?}) changed the learner"
            );
        }
        rig.assert_finite();
    }
});

/// After a successful regret the learner's words and posterior are unchanged
/// (only the workspace, which is scratch, may differ).
fn return_ok_ignoring_workspace(rig: &Rig, before: &(Vec<u64>, Vec<u64>)) {
    let now = rig.snapshot();
    assert_eq!(now.0, before.0);
    // Hypotheses (16 B) and log-weights (4 B each) come first in the storage,
    // after at most one word of alignment padding.
    let pad = usize::from(rig.storage.as_ptr() as usize % 16 != 0);
    let head = pad + 20 * N / 8;
    assert_eq!(now.1[..head], before.1[..head]);
}
