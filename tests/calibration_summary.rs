//! The summary that `examples/quickstart.rs` (part 3) and
//! `examples/calibration.rs` print over seeds: its means, standard errors and
//! paired differences against values worked by hand, and the sentence that
//! says what they mean, which must follow the numbers.

#[allow(dead_code)]
#[path = "../examples/shared/calibration_study.rs"]
mod calibration_study;

use calibration_study::stats::mean_se;
use calibration_study::{summary, Outcome};

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * b.abs().max(1.0)
}

#[test]
fn mean_and_standard_error_are_the_sample_mean_and_s_over_root_n() {
    // 1, 2, 3, 4: mean 2.5, squared deviations 5, s^2 = 5 / 3, s.e. = s / 2.
    let (m, se) = mean_se(&[1.0, 2.0, 3.0, 4.0]);
    assert!(close(m, 2.5));
    assert!(close(se, (5.0f64 / 3.0).sqrt() / 2.0));
    // A constant sample has no spread.
    assert_eq!(mean_se(&[0.25; 7]), (0.25, 0.0));
    // One value: a mean but no standard error; none: neither.
    let (m, se) = mean_se(&[3.0]);
    assert_eq!(m, 3.0);
    assert!(se.is_nan());
    let (m, se) = mean_se(&[]);
    assert!(m.is_nan() && se.is_nan());
}

/// Four seeds (k = 0..3) whose default-beta regret and MSE exceed the
/// fitted ones by `shift + spread k`; the one-type models' MSE by
/// `over + 0.01 k` and `under`.
fn outcomes(shift: f32, spread: f32, over: f32, under: f32) -> Vec<Outcome> {
    (0..4)
        .map(|k| {
            let base = 0.1 * (k + 1) as f32;
            let d = shift + spread * k as f32;
            Outcome {
                fitted: [0.1, 10.0, 1.0, 1.0],
                regret: [base, base + d, base, base],
                mse: [base, base + d, base + over + 0.01 * k as f32, base + under],
            }
        })
        .collect()
}

#[test]
fn summary_prints_means_standard_errors_and_paired_differences() {
    let text = summary(5, &outcomes(0.5, 0.1, 0.3, 0.0));
    assert!(text.contains("over 4 seeds (5 to 8)"), "{text}");
    // Fitted: 0.1 .. 0.4, mean 0.25, s.e. sqrt(0.05 / 3) / 2 = 0.0645.
    assert!(
        text.contains(
            "fitted                                       0.2500 ± 0.0645   0.2500 ± 0.0645"
        ),
        "{text}"
    );
    // Default minus fitted, paired: 0.5 .. 0.8, mean 0.65, s.e. 0.0645.
    let paired = text.split("paired by seed:").nth(1).unwrap();
    assert!(
        paired.contains(
            "default (beta = 1)                          +0.6500 ± 0.0645  +0.6500 ± 0.0645"
        ),
        "{text}"
    );
    // Over-estimated demonstrations: +0.3 .. +0.33 in MSE, regret unchanged.
    assert!(
        paired.contains("demonstrations 1 (over-estimated)   +0.0000 ± 0.0000  +0.3150 ± 0.0065"),
        "{text}"
    );
    let flat = text.replace('\n', " ");
    assert!(flat.contains("made the learned reward worse"), "{text}");
    assert!(
        flat.contains("regret +0.65 ± 0.06, reward MSE +0.65 ± 0.06"),
        "{text}"
    );
    assert!(
        flat.contains("over-estimating the noisy demonstrations' beta alone cost more"),
        "{text}"
    );
    assert!(!text.lines().any(|l| l.ends_with(' ')), "{text}");
}

#[test]
fn the_sentence_follows_the_numbers() {
    // Differences of -0.15, -0.05, 0.05, 0.15: mean 0, within noise, no claim.
    let text = summary(0, &outcomes(-0.15, 0.1, 0.0, 0.0));
    let flat = text.replace('\n', " ");
    assert!(
        flat.contains("within two standard errors of zero"),
        "{text}"
    );
    assert!(!flat.contains("made the learned reward worse"), "{text}");
    // Under-estimating the comparisons costs more: the sentence says so.
    let text = summary(0, &outcomes(0.5, 0.1, 0.0, 0.4));
    let flat = text.replace('\n', " ");
    assert!(
        flat.contains("under-estimating the careful comparisons' beta alone cost more"),
        "{text}"
    );
    // One seed: no standard error, no claim.
    let text = summary(0, &outcomes(0.5, 0.1, 0.3, 0.0)[..1]);
    assert!(
        text.contains("one seed carries no standard error"),
        "{text}"
    );
    assert!(!text.contains('±'), "{text}");
}

/// README quotes the table the quickstart's last part prints for its default
/// seeds (1 to 50): the quote must be what the study gives.
#[test]
fn readme_quotes_the_quickstart_summary_of_seeds_1_to_50() {
    let readme = include_str!("../README.md");
    let quote = readme
        .split("```text\n")
        .find(|b| b.starts_with("the same study over 50 seeds"))
        .and_then(|b| b.split("```").next())
        .expect("README quotes the quickstart's summary");
    let mut thetas = vec![betafit::Vec4::ZERO; 1000];
    betafit::posterior::super_fibonacci(&mut thetas);
    let outcomes: Vec<Outcome> = (1..=50)
        .map(|seed| calibration_study::calibration_study(seed, &thetas, false))
        .collect();
    let printed = summary(1, &outcomes);
    assert!(
        printed.starts_with(quote),
        "README's quote:\n{quote}\nthe study prints:\n{printed}"
    );
}
