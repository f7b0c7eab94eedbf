//! What every figure drawn from CSV files shares: reading `curve.csv` / `metrics.csv`
//! ([`Table`], [`read_curves`]), the redraw options ([`PlotOptions`]: x axis, smoothing),
//! and saving ([`save`]). Each study builds its chart from its own folder with these and
//! draws it when it finishes; [`crate::redraw`] (what `metarl plot` runs) recognises a folder
//! and calls the same builders, so restyling a figure never needs a rerun. This module knows
//! no study: studies depend on it, not the other way round.

use metarl_core::{Error, Result};
use metarl_draw::plot::{self, LineChart, Series};
use std::path::{Path, PathBuf};

/// A `metarl train` run's figure, in its folder (its SVG beside it).
pub const RUN_FIGURE: &str = "figure.png";

/// What the x axis counts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum XAxis {
    /// Environment steps.
    Steps,
    /// Iterations (PPO iterations of fine-tuning, or a run's `metrics.csv` rows).
    Iterations,
}

impl std::str::FromStr for XAxis {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "steps" => Ok(XAxis::Steps),
            "iterations" => Ok(XAxis::Iterations),
            other => Err(Error::invalid("--x", other, "steps or iterations")),
        }
    }
}

/// How to redraw: `None` keeps each figure's own choice.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PlotOptions {
    /// The x axis (`None`: steps for runs and morphology studies, iterations for reach ones).
    pub x: Option<XAxis>,
    /// Moving average over this many points (`None` or 1: the raw curves).
    pub smooth: Option<usize>,
}

/// Applies the options every figure takes after its builder: `--smooth N` (`N = 0` is an
/// error; 1 is the raw curves).
pub fn finish(mut chart: LineChart, opts: &PlotOptions) -> Result<LineChart> {
    if opts.smooth == Some(0) {
        return Err(Error::invalid(
            "--smooth",
            0,
            "a window of at least 1 point",
        ));
    }
    if let Some(n) = opts.smooth.filter(|&n| n > 1) {
        for s in &mut chart.series {
            s.mean = moving_average(&s.mean, n);
            s.lo = moving_average(&s.lo, n);
            s.hi = moving_average(&s.hi, n);
        }
        chart.caption = format!(
            "{} Smoothed: moving average over {n} points.",
            chart.caption
        );
    }
    Ok(chart)
}

/// Saves `charts` into `output` (format by extension), or, without one, as PNG and SVG at
/// `own` (the folder's own figure path); returns the files written.
pub fn save(charts: &[LineChart], output: Option<&Path>, own: &Path) -> Result<Vec<PathBuf>> {
    match output {
        Some(path) => {
            plot::save(charts, path)?;
            Ok(vec![path.to_path_buf()])
        }
        None => Ok(plot::save_png_and_svg(charts, own)?.to_vec()),
    }
}

/// Mean of the finite values among each point and the `n - 1` before it (NaN where none is).
pub fn moving_average(v: &[f64], n: usize) -> Vec<f64> {
    (0..v.len())
        .map(|i| {
            let w = &v[(i + 1).saturating_sub(n)..=i];
            let (sum, count) = w
                .iter()
                .filter(|x| x.is_finite())
                .fold((0.0, 0usize), |(s, c), x| (s + x, c + 1));
            if count == 0 {
                f64::NAN
            } else {
                sum / count as f64
            }
        })
        .collect()
}

/// A CSV file's header and rows (the files metarl writes: no quoting, no commas in fields).
pub struct Table {
    path: PathBuf,
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl Table {
    /// Reads `path` whole.
    pub fn read(path: &Path) -> Result<Table> {
        let text = metarl_core::io::read_to_string(path)?;
        let mut lines = text.lines().filter(|l| !l.trim().is_empty());
        let header: Vec<String> = lines
            .next()
            .ok_or_else(|| Error::Parse {
                path: path.to_path_buf(),
                what: "empty file, no CSV header".into(),
            })?
            .split(',')
            .map(|s| s.trim().to_string())
            .collect();
        let rows = lines
            .map(|l| l.split(',').map(|s| s.trim().to_string()).collect())
            .collect();
        Ok(Table {
            path: path.to_path_buf(),
            header,
            rows,
        })
    }

    fn index(&self, name: &str) -> Result<usize> {
        self.header
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| Error::Parse {
                path: self.path.clone(),
                what: format!("no `{name}` column (columns: {})", self.header.join(", ")),
            })
    }

    /// A column as numbers; empty, `nan` and `NaN` cells are NaN.
    pub fn numbers(&self, name: &str) -> Result<Vec<f64>> {
        let i = self.index(name)?;
        self.rows
            .iter()
            .enumerate()
            .map(|(r, row)| {
                let cell = row.get(i).map_or("", String::as_str);
                if cell.is_empty() || cell.eq_ignore_ascii_case("nan") {
                    return Ok(f64::NAN);
                }
                cell.parse().map_err(|_| Error::Parse {
                    path: self.path.clone(),
                    what: format!("row {}: `{name}` = `{cell}` is not a number", r + 2),
                })
            })
            .collect()
    }

    /// A column as text.
    pub fn strings(&self, name: &str) -> Result<Vec<String>> {
        let i = self.index(name)?;
        Ok(self
            .rows
            .iter()
            .map(|row| row.get(i).cloned().unwrap_or_default())
            .collect())
    }
}

/// One method's curve of a `curve.csv`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Curve {
    /// Method name as the CSV spells it (empty for single-method studies).
    pub method: String,
    /// Abscissae.
    pub x: Vec<f64>,
    /// Mean line.
    pub mean: Vec<f64>,
    /// Lower edge of the band.
    pub lo: Vec<f64>,
    /// Upper edge of the band.
    pub hi: Vec<f64>,
}

/// The curves of a `curve.csv`, per method in order of first appearance (one unnamed curve
/// without a `method` column).
pub fn read_curves(path: &Path, x: &str, lo: &str, hi: &str) -> Result<Vec<Curve>> {
    let t = Table::read(path)?;
    let methods = if t.header.iter().any(|h| h == "method") {
        t.strings("method")?
    } else {
        vec![String::new(); t.rows.len()]
    };
    let cols = [
        t.numbers(x)?,
        t.numbers("mean")?,
        t.numbers(lo)?,
        t.numbers(hi)?,
    ];
    let mut curves: Vec<Curve> = Vec::new();
    for (r, m) in methods.iter().enumerate() {
        let k = match curves.iter().position(|c| &c.method == m) {
            Some(k) => k,
            None => {
                curves.push(Curve {
                    method: m.clone(),
                    ..Curve::default()
                });
                curves.len() - 1
            }
        };
        let c = &mut curves[k];
        c.x.push(cols[0][r]);
        c.mean.push(cols[1][r]);
        c.lo.push(cols[2][r]);
        c.hi.push(cols[3][r]);
    }
    Ok(curves)
}

/// `dir/config.toml` as a `what` config.
pub fn load<T: serde::de::DeserializeOwned>(dir: &Path, what: &str) -> Result<T> {
    let path = dir.join("config.toml");
    let text = metarl_core::io::read_to_string(&path)?;
    toml::from_str(&text).map_err(|e| Error::Parse {
        path,
        what: format!("not a {what} config: {e}"),
    })
}

/// Rescales iteration abscissae to env steps (`per` samples per iteration).
pub fn to_steps(curves: &mut [Curve], per: f64) {
    for c in curves {
        c.x.iter_mut().for_each(|x| *x *= per);
    }
}

/// A `metarl train` run: the training episodes' return per `metrics.csv` row.
pub fn run_chart(dir: &Path, x: XAxis) -> Result<LineChart> {
    let config = crate::runs::train::load_config(dir)?;
    let t = Table::read(&dir.join("metrics.csv"))?;
    let xs = match x {
        XAxis::Steps => t.numbers("global_step")?,
        XAxis::Iterations => t.numbers("iteration")?,
    };
    let ret = t.numbers("charts/episodic_return")?;
    let nan = vec![f64::NAN; ret.len()];
    let algo = format!("{:?}", config.algo).to_uppercase();
    let env = config
        .env
        .get("name")
        .and_then(|v| v.as_str())
        .unwrap_or("?");
    Ok(LineChart {
        title: format!("{algo} on {env}"),
        x_label: match x {
            XAxis::Steps => "env steps".into(),
            XAxis::Iterations => "iteration".into(),
        },
        y_label: "episodic return".into(),
        caption: format!(
            "Mean return of the training episodes that ended in each iteration (seed {}; \
             gaps: no episode ended).",
            config.seed
        ),
        series: vec![Series {
            name: format!("{algo}, seed {}", config.seed),
            x: xs,
            mean: ret,
            lo: nan.clone(),
            hi: nan,
        }],
        ..LineChart::default()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moving_average_skips_gaps_and_keeps_the_length() {
        let v = [1.0, 3.0, f64::NAN, 5.0, 7.0];
        let m = moving_average(&v, 2);
        assert_eq!(m.len(), 5);
        assert_eq!([m[0], m[1], m[2], m[3], m[4]], [1.0, 2.0, 3.0, 5.0, 6.0]);
        assert_eq!(moving_average(&v, 1)[3], 5.0);
        assert!(moving_average(&[f64::NAN], 3)[0].is_nan());
    }

    #[test]
    fn curves_are_grouped_by_method_and_nan_spellings_all_read() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("curve.csv");
        std::fs::write(
            &p,
            "method,iteration,mean,seed_min,seed_max\na,0,0.1,0,0.2\na,1,NaN,,nan\nb,0,0.5,0.4,0.6\n",
        )
        .unwrap();
        let c = read_curves(&p, "iteration", "seed_min", "seed_max").unwrap();
        assert_eq!(c.len(), 2);
        assert_eq!(
            (c[0].method.as_str(), c[0].x.clone()),
            ("a", vec![0.0, 1.0])
        );
        assert!(c[0].mean[1].is_nan() && c[0].lo[1].is_nan() && c[0].hi[1].is_nan());
        assert_eq!(c[1].hi, [0.6]);
        let e = read_curves(&p, "env_steps", "seed_min", "seed_max")
            .unwrap_err()
            .to_string();
        assert!(e.contains("env_steps") && e.contains("curve.csv"), "{e}");
    }
}
