//! Mean and standard error of a sample, for the examples' summaries over
//! seeds (`tests/stats.rs` checks them against values worked by hand).

/// The mean of `xs` and its standard error `s / sqrt(n)`, with `s` the
/// sample standard deviation (divisor `n - 1`). The standard error is NaN
/// for fewer than two values, and both are NaN for none.
pub fn mean_se(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let ss: f64 = xs.iter().map(|x| (x - mean) * (x - mean)).sum();
    let se = (ss / (n - 1.0)).sqrt() / n.sqrt();
    (mean, if xs.len() < 2 { f64::NAN } else { se })
}
