//! Arbitrary call sequences on a `bf_marginal` and a `bf_calibration` with
//! arbitrary values: no crash; a failed call changes nothing; the marginal's
//! reward log-weights hold no NaN or +inf and its beta quantiles are on the
//! grid; a calibration selection has a finite EIG and names an offered design.
#![no_main]

use betafit_ffi::*;
use libfuzzer_sys::fuzz_target;

mod common;
use common::{walk, Bytes, Rig};

/// Storage of the marginal learner: room for 16 hypotheses on 40 points of a
/// 16-cell world (larger configurations are refused as too small).
const M_BYTES: usize = 8 + 20 * 16 + 16 * 16 * 40 + 96 * 16;
const CAPACITY: usize = 5;

fn words<T>(x: &T, n: usize) -> Vec<u64> {
    // SAFETY: every bf_ object is `n` u64 words.
    unsafe { std::slice::from_raw_parts((x as *const T).cast::<u64>(), n) }.to_vec()
}

fn options(b: &mut Bytes<'_>, max: u8) -> Vec<bf_features> {
    let n = b.u8() % max;
    (0..n)
        .map(|_| bf_features {
            phi: [b.f32(), b.f32(), b.f32(), b.f32()],
            goal: b.f32(),
        })
        .collect()
}

fn reward(b: &mut Bytes<'_>) -> bf_reward {
    bf_reward {
        w: [b.f32(), b.f32(), b.f32(), b.f32()],
    }
}

fuzz_target!(|data: &[u8]| {
    let mut b = Bytes(data);
    let rig = Rig::new(u64::from(b.u8()), 1 + u32::from(b.u8() % 24));
    let world: *const bf_world = &*rig.world;
    let mut m_storage = vec![0u64; M_BYTES / 8 + 1];
    let mut c_storage = vec![0u64; 4096];
    // SAFETY: zeroed objects are valid (not initialised); every pointer below
    // is to a live local, box or vector, valid for its length; the storages
    // stay lent to their objects.
    let mut m: Box<bf_marginal> = Box::new(unsafe { std::mem::zeroed() });
    let mut cal: Box<bf_calibration> = Box::new(unsafe { std::mem::zeroed() });
    let (mp, cp): (*mut bf_marginal, *mut bf_calibration) = (&mut *m, &mut *cal);
    let msp = m_storage.as_mut_ptr().cast();
    unsafe {
        assert_eq!(bf_marginal_init(mp, world, 8, msp, M_BYTES), bf_status::Ok);
        let mut need = 0;
        assert_eq!(
            bf_calibration_storage_size(world, CAPACITY, &mut need),
            bf_status::Ok
        );
        assert!(need <= 8 * c_storage.len());
        let s = bf_calibration_init(cp, world, CAPACITY, c_storage.as_mut_ptr().cast(), need);
        assert_eq!(s, bf_status::Ok);
    }
    let (mut c1, mut a1, mut c2, mut a2) = ([0u16; 70], [0u8; 70], [0u16; 70], [0u8; 70]);
    while !b.is_empty() {
        let m_before = (words(&*m, BF_MARGINAL_WORDS), m_storage.clone());
        let c_before = (words(&*cal, BF_CALIBRATION_WORDS), c_storage.clone());
        let op = b.u8() % 14;
        // SAFETY: as above.
        let status = unsafe {
            match op {
                0 => {
                    let k = (b.u8() % 10) as usize;
                    let mut walks = Vec::new();
                    let mut store = vec![([0u16; 70], [0u8; 70]); k];
                    for (c, a) in store.iter_mut() {
                        walks.push(walk(&mut b, c, a));
                    }
                    bf_marginal_observe_demonstrations(mp, walks.as_ptr(), walks.len())
                }
                1 => {
                    let x = walk(&mut b, &mut c1, &mut a1);
                    let y = walk(&mut b, &mut c2, &mut a2);
                    bf_marginal_observe_comparison(mp, &x, &y, b.u32() % 3)
                }
                2 => {
                    let x = walk(&mut b, &mut c1, &mut a1);
                    bf_marginal_observe_estop(mp, &x, (b.u8() % 30) as usize)
                }
                3 => {
                    let o = options(&mut b, 70);
                    bf_marginal_observe_choice(mp, o.as_ptr(), o.len(), (b.u8() % 70) as usize)
                }
                4 => {
                    // Read only: a beta marginal on the grid.
                    let (k, q) = (b.u32() % 5, b.unit());
                    let mut out = bf_beta_bayes::default();
                    let s = bf_marginal_beta(mp, k, q, &mut out);
                    if s == bf_status::Ok {
                        let mut g = bf_beta_grid::DEFAULT;
                        assert_eq!(bf_marginal_grid(mp, &mut g), bf_status::Ok);
                        let mut betas = vec![0.0f32; g.points as usize];
                        let s = bf_marginal_grid_betas(mp, betas.as_mut_ptr(), betas.len());
                        assert_eq!(s, bf_status::Ok);
                        let (lo, hi) = (
                            betas[0] * (1.0 - 1e-5),
                            betas[betas.len() - 1] * (1.0 + 1e-5),
                        );
                        for x in [out.q05, out.median, out.q95, out.quantile] {
                            assert!(x.is_finite() && x >= lo && x <= hi, "{out:?} {betas:?}");
                        }
                    }
                    assert_eq!((words(&*m, BF_MARGINAL_WORDS), m_storage.clone()), m_before);
                    s
                }
                5 => bf_marginal_reset(mp),
                6 => {
                    let n = b.u8() % 20;
                    let hyps: Vec<f32> = (0..n).map(|_| b.f32()).collect();
                    let grid = bf_beta_grid {
                        beta_min: b.f32().abs(),
                        beta_max: b.f32().abs(),
                        points: u32::from(b.u8() % 50),
                        prior_mean: b.f32(),
                        prior_sd: b.f32(),
                    };
                    bf_marginal_init_custom(
                        mp,
                        world,
                        hyps.as_ptr(),
                        hyps.len(),
                        &grid,
                        msp,
                        M_BYTES,
                    )
                }
                7 => {
                    let (t, x) = (reward(&mut b), walk(&mut b, &mut c1, &mut a1));
                    bf_calibration_add_demonstration(cp, t, &x)
                }
                8 => {
                    let t = reward(&mut b);
                    let x = walk(&mut b, &mut c1, &mut a1);
                    let y = walk(&mut b, &mut c2, &mut a2);
                    bf_calibration_add_comparison(cp, t, &x, &y, b.u32() % 3)
                }
                9 => {
                    let (t, x) = (reward(&mut b), walk(&mut b, &mut c1, &mut a1));
                    bf_calibration_add_estop(cp, t, &x, (b.u8() % 30) as usize)
                }
                10 => {
                    let t = reward(&mut b);
                    let o = options(&mut b, 10);
                    bf_calibration_add_choice(cp, t, o.as_ptr(), o.len(), (b.u8() % 10) as usize)
                }
                11 => bf_calibration_clear(cp),
                _ => {
                    // Select among designs of the types picked by a bit mask.
                    let t = reward(&mut b);
                    let mask = b.u8();
                    let starts: Vec<u16> =
                        (0..b.u8() % 3).map(|_| u16::from(b.u8() % 20)).collect();
                    let samples = (b.u8() % 3) as usize;
                    let x = walk(&mut b, &mut c1, &mut a1);
                    let y = walk(&mut b, &mut c2, &mut a2);
                    let designs = [bf_comparison { a: x, b: y }];
                    let estops = [x, y];
                    let o = options(&mut b, 70);
                    let sets = [bf_choice_set {
                        options: o.as_ptr(),
                        n_options: o.len(),
                    }];
                    let n = |k: u8, len: usize| if mask & (1 << k) != 0 { len } else { 0 };
                    let counts = [n(0, starts.len()), n(1, 1), n(2, 2), n(3, 1)];
                    let cost = |b: &mut Bytes<'_>| {
                        if b.u8() < 220 {
                            0.1 + 4.0 * b.unit()
                        } else {
                            b.f32()
                        }
                    };
                    let offers = bf_offers {
                        starts: starts.as_ptr(),
                        n_starts: counts[0],
                        samples,
                        demonstration_cost: cost(&mut b),
                        comparisons: designs.as_ptr(),
                        n_comparisons: counts[1],
                        comparison_cost: cost(&mut b),
                        estops: estops.as_ptr(),
                        n_estops: counts[2],
                        estop_cost: cost(&mut b),
                        choices: sets.as_ptr(),
                        n_choices: counts[3],
                        choice_cost: cost(&mut b),
                    };
                    let mut need = 0;
                    let _ = bf_calibration_select_scratch_size(cp, &offers, &mut need);
                    let mut scratch = vec![0u64; need / 8 + 1];
                    let short = 8 * usize::from(b.u8() % 3);
                    let mut sel = bf_selection::default();
                    let seed = u64::from(b.u32());
                    let sp = scratch.as_mut_ptr().cast();
                    let s = bf_calibration_select(
                        cp,
                        t,
                        &offers,
                        seed,
                        sp,
                        need.saturating_sub(short),
                        &mut sel,
                    );
                    if s == bf_status::Ok {
                        let k = sel.kind as usize;
                        assert!(
                            k < 4 && (sel.index as usize) < counts[k],
                            "{sel:?} {counts:?}"
                        );
                        assert!(sel.eig.is_finite() && sel.eig > -1e-4, "{sel:?}");
                        assert_eq!(sel.best_eig[k].to_bits(), sel.eig.to_bits(), "{sel:?}");
                    }
                    // The records and the object never change (the workspace is
                    // scratch; on failure it too is checked below).
                    assert_eq!(words(&*cal, BF_CALIBRATION_WORDS), c_before.0);
                    let pad = c_storage.as_ptr().cast::<u8>().align_offset(16).min(8);
                    let end = (pad + BF_CALIBRATION_STORAGE_PER_RECORD * CAPACITY) / 8;
                    assert_eq!(c_storage[..end], c_before.1[..end]);
                    s
                }
            }
        };
        if status != bf_status::Ok {
            let what = format!("op {op} failed with {status:?} but changed");
            assert_eq!(
                (words(&*m, BF_MARGINAL_WORDS), m_storage.clone()),
                m_before,
                "{what} the marginal"
            );
            assert_eq!(
                (words(&*cal, BF_CALIBRATION_WORDS), c_storage.clone()),
                c_before,
                "{what} the calibration"
            );
        }
        let mut n = 0;
        // SAFETY: a live marginal learner and outputs.
        unsafe {
            assert_eq!(bf_marginal_hypothesis_count(mp, &mut n), bf_status::Ok);
            let mut w = vec![0.0f32; n];
            assert_eq!(
                bf_marginal_log_weights(mp, w.as_mut_ptr(), n),
                bf_status::Ok
            );
            assert!(
                w.iter().all(|x| !x.is_nan() && *x != f32::INFINITY),
                "{w:?}"
            );
            let mut sum = bf_summary::default();
            assert_eq!(bf_marginal_summary(mp, &mut sum), bf_status::Ok);
            assert!(sum.entropy.is_finite() && sum.mean.iter().all(|x| x.is_finite()));
        }
    }
});
