//! Rows, CSV files, summaries (mean, standard error, median) and Markdown tables.

use std::io::{self, BufRead, Write};
use std::path::Path;

/// One result: a cell's labels, the seed index and the measured values.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    /// Cell index (job order; set by the runner).
    pub cell: usize,
    /// Seed index (set by the runner).
    pub seed: usize,
    /// Labels, e.g. `("type", "demonstration")`, `("method", "Fitted")`.
    pub keys: Vec<(String, String)>,
    /// Values, e.g. `("regret", 0.12)`.
    pub values: Vec<(String, f64)>,
}

impl Row {
    /// A row with labels and values (cell and seed are filled in by the runner).
    pub fn new(keys: &[(&str, String)], values: &[(&str, f64)]) -> Self {
        Row {
            cell: 0,
            seed: 0,
            keys: keys
                .iter()
                .map(|(k, v)| (k.to_string(), v.clone()))
                .collect(),
            values: values.iter().map(|(k, v)| (k.to_string(), *v)).collect(),
        }
    }

    /// The value of label `key`.
    pub fn key(&self, key: &str) -> Option<&str> {
        self.keys
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }

    /// The value named `name`.
    pub fn value(&self, name: &str) -> Option<f64> {
        self.values.iter().find(|(k, _)| k == name).map(|(_, v)| *v)
    }
}

/// Rows in job order: by cell, then seed, keeping each job's own order.
pub fn sort_rows(rows: &mut [Row]) {
    rows.sort_by_key(|r| (r.cell, r.seed));
}

fn bad(msg: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidData, msg)
}

/// Write rows as CSV: `cell, <labels>, seed, <values>`.
pub fn write_rows(path: &Path, rows: &[Row]) -> io::Result<()> {
    let mut f = io::BufWriter::new(std::fs::File::create(path)?);
    let Some(first) = rows.first() else {
        return f.flush();
    };
    let mut header = vec!["cell".to_string()];
    header.extend(first.keys.iter().map(|(k, _)| k.clone()));
    header.push("seed".into());
    header.extend(first.values.iter().map(|(k, _)| k.clone()));
    writeln!(f, "{}", header.join(","))?;
    for r in rows {
        let same = r.keys.len() == first.keys.len()
            && r.values.len() == first.values.len()
            && r.keys.iter().zip(&first.keys).all(|(a, b)| a.0 == b.0)
            && r.values.iter().zip(&first.values).all(|(a, b)| a.0 == b.0);
        if !same {
            return Err(bad(format!("row with other columns: {r:?}")));
        }
        if r.keys
            .iter()
            .any(|(_, v)| v.contains(',') || v.contains('\n'))
        {
            return Err(bad(format!("a label with a comma or newline: {r:?}")));
        }
        let mut line = vec![r.cell.to_string()];
        line.extend(r.keys.iter().map(|(_, v)| v.clone()));
        line.push(r.seed.to_string());
        line.extend(r.values.iter().map(|(_, v)| format!("{v}")));
        writeln!(f, "{}", line.join(","))?;
    }
    f.flush()
}

/// Read rows written by [`write_rows`].
pub fn read_rows(path: &Path) -> io::Result<Vec<Row>> {
    let f = io::BufReader::new(std::fs::File::open(path)?);
    let mut lines = f.lines();
    let Some(header) = lines.next() else {
        return Ok(Vec::new());
    };
    let header: Vec<String> = header?.split(',').map(str::to_string).collect();
    let seed_col = header
        .iter()
        .position(|h| h == "seed")
        .ok_or_else(|| bad(format!("{}: no seed column", path.display())))?;
    if header.first().map(String::as_str) != Some("cell") {
        return Err(bad(format!("{}: no cell column", path.display())));
    }
    let mut rows = Vec::new();
    for line in lines {
        let line = line?;
        if line.is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != header.len() {
            return Err(bad(format!("{}: ragged line {line}", path.display())));
        }
        let num = |s: &str| s.parse::<usize>().map_err(|e| bad(format!("{s}: {e}")));
        let keys = (1..seed_col)
            .map(|i| (header[i].clone(), f[i].to_string()))
            .collect();
        let mut values = Vec::new();
        for i in seed_col + 1..header.len() {
            let v: f64 = f[i].parse().map_err(|e| bad(format!("{}: {e}", f[i])))?;
            values.push((header[i].clone(), v));
        }
        rows.push(Row {
            cell: num(f[0])?,
            seed: num(f[seed_col])?,
            keys,
            values,
        });
    }
    Ok(rows)
}

/// The rows of one label combination, summarised.
#[derive(Clone, Debug, PartialEq)]
pub struct Group {
    /// The labels.
    pub keys: Vec<(String, String)>,
    /// Number of rows (seeds).
    pub n: usize,
    /// Per value: mean.
    pub mean: Vec<f64>,
    /// Per value: standard error of the mean (`sd / sqrt(n)`, 0 for one row).
    pub se: Vec<f64>,
    /// Per value: median.
    pub median: Vec<f64>,
}

impl Group {
    /// The value of label `key`.
    pub fn key(&self, key: &str) -> Option<&str> {
        self.keys
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }
}

/// Every label combination of an experiment, in order of first appearance.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    /// Value names.
    pub metrics: Vec<String>,
    /// The groups.
    pub groups: Vec<Group>,
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    }
}

impl Summary {
    /// Group rows by their labels.
    pub fn of(rows: &[Row]) -> Self {
        let metrics: Vec<String> = rows
            .first()
            .map(|r| r.values.iter().map(|(k, _)| k.clone()).collect())
            .unwrap_or_default();
        let mut order: Vec<Vec<(String, String)>> = Vec::new();
        let mut members: Vec<Vec<&Row>> = Vec::new();
        for r in rows {
            match order.iter().position(|k| *k == r.keys) {
                Some(i) => members[i].push(r),
                None => {
                    order.push(r.keys.clone());
                    members.push(vec![r]);
                }
            }
        }
        let groups = order
            .into_iter()
            .zip(members)
            .map(|(keys, rs)| {
                let n = rs.len();
                let mut mean = Vec::new();
                let mut se = Vec::new();
                let mut med = Vec::new();
                for m in &metrics {
                    let mut v: Vec<f64> = rs.iter().filter_map(|r| r.value(m)).collect();
                    let mu = v.iter().sum::<f64>() / v.len().max(1) as f64;
                    let var = if v.len() > 1 {
                        v.iter().map(|x| (x - mu) * (x - mu)).sum::<f64>() / (v.len() - 1) as f64
                    } else {
                        0.0
                    };
                    mean.push(mu);
                    se.push((var / v.len().max(1) as f64).sqrt());
                    med.push(median(&mut v));
                }
                Group {
                    keys,
                    n,
                    mean,
                    se,
                    median: med,
                }
            })
            .collect();
        Summary { metrics, groups }
    }

    /// Write `<labels>, n, <value>_mean, <value>_se, <value>_median, ...`.
    pub fn write(&self, path: &Path) -> io::Result<()> {
        let mut f = io::BufWriter::new(std::fs::File::create(path)?);
        let Some(first) = self.groups.first() else {
            return f.flush();
        };
        let mut header: Vec<String> = first.keys.iter().map(|(k, _)| k.clone()).collect();
        header.push("n".into());
        for m in &self.metrics {
            header.push(format!("{m}_mean"));
            header.push(format!("{m}_se"));
            header.push(format!("{m}_median"));
        }
        writeln!(f, "{}", header.join(","))?;
        for g in &self.groups {
            let mut line: Vec<String> = g.keys.iter().map(|(_, v)| v.clone()).collect();
            line.push(g.n.to_string());
            for i in 0..self.metrics.len() {
                line.push(format!("{}", g.mean[i]));
                line.push(format!("{}", g.se[i]));
                line.push(format!("{}", g.median[i]));
            }
            writeln!(f, "{}", line.join(","))?;
        }
        f.flush()
    }

    fn metric_index(&self, metric: &str) -> Option<usize> {
        self.metrics.iter().position(|m| m == metric)
    }

    /// The group whose labels include all of `sel`.
    pub fn find(&self, sel: &[(&str, &str)]) -> Option<&Group> {
        self.groups
            .iter()
            .find(|g| sel.iter().all(|(k, v)| g.key(k) == Some(v)))
    }

    /// `(mean, se)` of `metric` in the group selected by `sel`.
    pub fn stat(&self, sel: &[(&str, &str)], metric: &str) -> Option<(f64, f64)> {
        let i = self.metric_index(metric)?;
        self.find(sel).map(|g| (g.mean[i], g.se[i]))
    }

    /// The median of `metric` in the group selected by `sel`.
    pub fn median(&self, sel: &[(&str, &str)], metric: &str) -> Option<f64> {
        let i = self.metric_index(metric)?;
        self.find(sel).map(|g| g.median[i])
    }

    /// Distinct values of label `key` (among groups matching `sel`), in order.
    pub fn values(&self, key: &str, sel: &[(&str, &str)]) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        for g in &self.groups {
            if !sel.iter().all(|(k, v)| g.key(k) == Some(v)) {
                continue;
            }
            if let Some(v) = g.key(key) {
                if !out.iter().any(|o| o == v) {
                    out.push(v.to_string());
                }
            }
        }
        out
    }

    /// Seeds per group (the largest count).
    pub fn seeds(&self) -> usize {
        self.groups.iter().map(|g| g.n).max().unwrap_or(0)
    }

    /// A Markdown table of `metric` ("mean ± se"): one line per combination
    /// of the `rows` labels (among groups matching `sel`), one column per
    /// value of the `col` label.
    pub fn pivot(
        &self,
        sel: &[(&str, &str)],
        rows: &[&str],
        col: &str,
        metric: &str,
        digits: usize,
    ) -> String {
        let cols = self.values(col, sel);
        let mut combos: Vec<Vec<String>> = Vec::new();
        for g in &self.groups {
            if !sel.iter().all(|(k, v)| g.key(k) == Some(v)) {
                continue;
            }
            let c: Vec<String> = rows
                .iter()
                .map(|k| g.key(k).unwrap_or("").to_string())
                .collect();
            if !combos.contains(&c) {
                combos.push(c);
            }
        }
        let mut s = String::new();
        s += &format!("| {} | {} |\n", rows.join(" | "), cols.join(" | "));
        s += &format!(
            "|{}|{}\n",
            rows.iter().map(|_| "---").collect::<Vec<_>>().join("|"),
            cols.iter().map(|_| "---:|").collect::<String>()
        );
        for c in &combos {
            let mut line = format!("| {} |", c.join(" | "));
            for v in &cols {
                let mut q: Vec<(&str, &str)> = sel.to_vec();
                for (k, x) in rows.iter().zip(c) {
                    q.push((k, x));
                }
                q.push((col, v));
                match self.stat(&q, metric) {
                    Some((m, e)) => line += &format!(" {m:.digits$} ± {e:.digits$} |"),
                    None => line += " |",
                }
            }
            s += &line;
            s.push('\n');
        }
        s
    }
}
