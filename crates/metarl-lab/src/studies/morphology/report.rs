//! What a finished study writes from its cells' curves: the aggregated curves and CSVs, the
//! figure (and the seed's two-panel Figures 2 and 3), `report.md` and its verdicts.

use super::{
    JobCurve, MethodCurve, MethodResult, MorphologyConfig, MorphologySummary, load_config, mean,
};
use crate::figures;
use metarl_core::{Error, Result, Task};
use metarl_draw::plot::{LineChart, Series};
use metarl_records::run::RunDir;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The study's own figure, in its folder (its SVG beside it).
pub const FIGURE: &str = "return_vs_steps.png";

/// Mean and spread over seeds of `method`'s curves (points matched by index; every seed of a
/// method has the same evaluation steps).
pub fn aggregate(method: &str, curves: &[JobCurve]) -> MethodCurve {
    let mine: Vec<&JobCurve> = curves.iter().filter(|c| c.method == method).collect();
    let len = mine.iter().map(|c| c.points.len()).min().unwrap_or(0);
    let col = |i: usize| -> Vec<f64> { mine.iter().map(|c| c.points[i].eval_return).collect() };
    let mut out = MethodCurve {
        method: method.into(),
        env_steps: Vec::with_capacity(len),
        mean: Vec::with_capacity(len),
        min: Vec::with_capacity(len),
        max: Vec::with_capacity(len),
        std: Vec::with_capacity(len),
    };
    for i in 0..len {
        let v = col(i);
        let m = mean(&v);
        out.env_steps.push(mine[0].points[i].env_steps);
        out.mean.push(m);
        out.min
            .push(v.iter().copied().fold(f64::INFINITY, f64::min));
        out.max
            .push(v.iter().copied().fold(f64::NEG_INFINITY, f64::max));
        out.std
            .push((v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt());
    }
    out
}

pub(super) fn method_result(
    method: &str,
    agg: &MethodCurve,
    curves: &[JobCurve],
    total: u64,
) -> MethodResult {
    let mine: Vec<&JobCurve> = curves.iter().filter(|c| c.method == method).collect();
    let finals: Vec<f64> = mine
        .iter()
        .map(|c| c.points.last().map_or(f64::NAN, |p| p.eval_return))
        .collect();
    // Points after 3/4 of the budget (at least the last one).
    let late: Vec<f64> = mine
        .iter()
        .map(|c| {
            let v: Vec<f64> = c
                .points
                .iter()
                .filter(|p| p.env_steps * 4 >= total * 3)
                .map(|p| p.eval_return)
                .collect();
            if v.is_empty() {
                c.points.last().map_or(f64::NAN, |p| p.eval_return)
            } else {
                mean(&v)
            }
        })
        .collect();
    let wall: f64 = mine.iter().map(|c| c.wall_seconds).sum();
    let steps: u64 = mine
        .iter()
        .map(|c| c.points.last().map_or(0, |p| p.env_steps))
        .sum();
    MethodResult {
        method: method.into(),
        final_return: mean(&finals),
        final_range: (
            finals.iter().copied().fold(f64::INFINITY, f64::min),
            finals.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        ),
        late_return: mean(&late),
        initial_return: agg.mean.first().copied().unwrap_or(f64::NAN),
        mean_over_curve: mean(&agg.mean),
        wall_seconds: wall,
        steps_per_second: steps as f64 / wall.max(1e-9),
    }
}

pub(super) fn write_metrics(run: &RunDir, curves: &[JobCurve]) -> Result<()> {
    let tasks = curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.per_task.len()))
        .max()
        .unwrap_or(0);
    let mut s = String::from("method,seed,env_steps,eval_return,train_return");
    for k in 0..tasks {
        let _ = write!(s, ",eval_return_task{k}");
    }
    s.push('\n');
    let num = metarl_records::metrics::csv_number;
    for c in curves {
        for p in &c.points {
            let _ = write!(
                s,
                "{},{},{},{},{}",
                c.method,
                c.seed,
                p.env_steps,
                num(p.eval_return),
                num(p.train_return)
            );
            for v in &p.per_task {
                let _ = write!(s, ",{}", num(*v));
            }
            s.push('\n');
        }
    }
    metarl_core::io::write_atomic_str(&run.file("metrics.csv"), &s)
}

pub(super) fn write_curve(run: &RunDir, agg: &[MethodCurve]) -> Result<()> {
    let num = metarl_records::metrics::csv_number;
    let mut s = String::from("method,env_steps,mean,min,max,std\n");
    for a in agg {
        for i in 0..a.mean.len() {
            let _ = writeln!(
                s,
                "{},{},{},{},{},{}",
                a.method,
                a.env_steps[i],
                num(a.mean[i]),
                num(a.min[i]),
                num(a.max[i]),
                num(a.std[i])
            );
        }
    }
    metarl_core::io::write_atomic_str(&run.file("curve.csv"), &s)
}

/// Display name of a method.
pub fn method_label(m: &str) -> &str {
    match m {
        "mtppo" => "MT-PPO",
        "mql" => "MQL",
        "td3-context" => "TD3-context (no adaptation)",
        other => other,
    }
}

/// The figure: evaluation return vs training env steps, mean over seeds with the min-max band.
pub fn plot(config: &MorphologyConfig, agg: &[MethodCurve]) -> LineChart {
    let (what, fig) = panel_subject(config);
    LineChart {
        title: format!("{}: {what} (seed 003 Fig. {fig})", config.env),
        x_label: "training env steps".into(),
        y_label: "eval return".into(),
        caption: format!(
            "Return of the deterministic policy over {}-step evaluation episodes, mean of {} \
             seeds; band: min-max over seeds.",
            config.max_episode_steps,
            config.seeds.len()
        ),
        series: agg
            .iter()
            .map(|a| Series {
                name: method_label(&a.method).into(),
                x: a.env_steps.iter().map(|&s| s as f64).collect(),
                mean: a.mean.clone(),
                lo: a.min.clone(),
                hi: a.max.clone(),
            })
            .collect(),
        x_range: Some((0.0, config.total_steps as f64)),
        ..LineChart::default()
    }
}

/// The seed's Figure 2 (multitask) or 3 (zeroshot) from studies of one experiment, e.g.
/// HalfCheetah's and Ant's: one panel per study, left to right in the order given. A finished
/// study's panel is its own figure, redrawn from its `curve.csv` ([`crate::figures`]); a study
/// still running gets a panel of its curves so far (see [`interim_plot`]).
pub fn figure(dirs: &[PathBuf]) -> Result<Vec<LineChart>> {
    if dirs.is_empty() {
        return Err(Error::Usage(
            "a figure needs the run folders of studies: --studies DIR,DIR".into(),
        ));
    }
    let mut first: Option<(String, &Path)> = None;
    let mut panels = Vec::with_capacity(dirs.len());
    for dir in dirs {
        let config = load_config(dir)?;
        let charts = [chart(dir)?];
        match &first {
            None => first = Some((config.experiment.clone(), dir)),
            Some((experiment, d)) if *experiment != config.experiment => {
                return Err(Error::invalid(
                    format!("--studies {}", dir.display()),
                    &config.experiment,
                    format!(
                        "studies of one experiment (figure of {experiment}, from {})",
                        d.display()
                    ),
                ));
            }
            Some(_) => {}
        }
        panels.extend(charts);
    }
    Ok(panels)
}

/// The panel of a study still running (no `curve.csv` yet): [`interim_plot`] of its cells'
/// curves so far.
pub fn running_chart(dir: &Path, config: &MorphologyConfig) -> Result<LineChart> {
    let curves = super::cells::curves_so_far(dir)?;
    if curves.is_empty() {
        return Err(Error::Usage(format!(
            "{}: no cell of the study has checkpointed yet, so there is nothing to draw; \
             see `metarl study morphology --status {}`",
            dir.display(),
            dir.display()
        )));
    }
    Ok(interim_plot(config, &curves))
}

/// What a panel shows and which of the seed's figures it is.
fn panel_subject(config: &MorphologyConfig) -> (&'static str, u8) {
    if config.zero_shot() {
        ("zero-shot on the held-out variant", 3)
    } else {
        ("multi-task, mean over 3 variants", 2)
    }
}

/// The figure of a study still running, from its cells' curves so far: each method's mean and
/// min-max band over the seeds it has curves of, up to the shortest of them (so every point
/// is a mean over the same seeds); the title says the study is in progress, the x-axis label
/// how many seeds of each method and how far. Methods without a curve yet are left out.
pub fn interim_plot(config: &MorphologyConfig, curves: &[JobCurve]) -> LineChart {
    let methods: Vec<&String> = config
        .methods
        .iter()
        .filter(|m| curves.iter().any(|c| &c.method == *m))
        .collect();
    let agg: Vec<MethodCurve> = methods.iter().map(|m| aggregate(m, curves)).collect();
    let mut chart = plot(config, &agg);
    chart.title = format!("{}: {}, in progress", config.env, panel_subject(config).0);
    chart.caption = format!(
        "Return of the deterministic policy over {}-step evaluation episodes, mean of the \
         seeds so far; band: min-max over them.",
        config.max_episode_steps
    );
    let so_far: Vec<String> = methods
        .iter()
        .zip(&agg)
        .map(|(m, a)| {
            let seeds = curves.iter().filter(|c| &c.method == *m).count();
            let to = a.env_steps.last().copied().unwrap_or(0);
            // The legend has the long names; here the short ones keep the line in the panel.
            let name = method_label(m).split(" (").next().unwrap_or(m);
            format!(
                "{name} {seeds}/{} seeds to {}",
                config.seeds.len(),
                steps_label(to)
            )
        })
        .collect();
    chart.caption = format!("{} So far: {}.", chart.caption, so_far.join(", "));
    chart
}

/// `1.2M`, `725k`, `950`: env steps for a legend.
fn steps_label(steps: u64) -> String {
    if steps >= 1_000_000 {
        let m = format!("{:.2}", steps as f64 / 1e6);
        format!("{}M", m.trim_end_matches('0').trim_end_matches('.'))
    } else if steps >= 1000 {
        format!("{}k", steps / 1000)
    } else {
        steps.to_string()
    }
}

/// What the seed says for this body and experiment (seed 003, sections 3.2 and 3.3).
pub fn seed_claim(env: &str, experiment: &str) -> &'static str {
    match (env, experiment) {
        ("half-cheetah", "multitask") => {
            "MQL outperformed MT-PPO on HalfCheetah in the multi-task experiment."
        }
        ("ant", "multitask") => {
            "On Ant, MT-PPO performed about as well as MQL but was much slower to reach that level."
        }
        (_, "zeroshot") => {
            "MQL outperformed MT-PPO on the held-out variant (both Ant and HalfCheetah); MT-PPO \
             improved too, but slowly."
        }
        _ => "",
    }
}

/// `report.md`: the setup, the results table, who wins, the seed's claim and whether this run
/// agrees with it.
pub(super) fn report(config: &MorphologyConfig, s: &MorphologySummary) -> String {
    let mut r = String::new();
    report_setup(&mut r, config, s);
    report_table(&mut r, s);
    let _ = writeln!(r, "## Who wins\n");
    report_leader(&mut r, s);
    report_adaptation(&mut r, config, s);
    let _ = writeln!(r, "## The seed\n\n{}\n", seed_claim(&s.env, &s.experiment));
    let _ = writeln!(r, "{}\n", agreement(s));
    let _ = writeln!(
        r,
        "Every evaluation is in `metrics.csv`, the aggregated curves in `curve.csv`, per-job \
         figures in `summary.json`."
    );
    r
}

/// The report's title, the tasks (by leg scale), the budget and evaluation settings, and the
/// figure.
fn report_setup(r: &mut String, config: &MorphologyConfig, s: &MorphologySummary) {
    let _ = writeln!(
        r,
        "# morphology: {} on {} ({} preset)\n",
        s.experiment, s.env, s.preset
    );
    let scales = |ts: &[Task]| -> String {
        ts.iter()
            .map(|t| match t {
                Task::LegScale { scales } => format!("{:.3}", scales.first().unwrap_or(&f64::NAN)),
                other => other.describe(),
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    let _ = writeln!(
        r,
        "Training tasks (leg scale): {}; evaluation tasks: {}{}.\n",
        scales(&s.split.train),
        scales(&s.split.eval),
        if config.zero_shot() {
            " (held out)"
        } else {
            " (the training tasks)"
        }
    );
    let _ = writeln!(
        r,
        "{} training env steps per method and seed, seeds {:?}; evaluation every {} steps, {} \
         deterministic episode(s) of at most {} steps per evaluation task. MT-PPO: {} copy per \
         task, {} steps per copy per rollout, task id in the observation: {}.\n",
        s.total_steps,
        s.seeds,
        config.eval_every,
        config.eval_episodes,
        config.max_episode_steps,
        config.mtppo.envs_per_task,
        config.mtppo.ppo.num_steps,
        if config.mtppo.task_id { "yes" } else { "no" }
    );
    let _ = writeln!(
        r,
        "![return vs env steps](return_vs_steps.png) ([SVG](return_vs_steps.svg))\n"
    );
}

/// The table of every method's figures.
fn report_table(r: &mut String, s: &MorphologySummary) {
    let _ = writeln!(
        r,
        "| method | before training | final (seed range) | last quarter | mean over curve | wall time | env steps/s |\n| --- | --- | --- | --- | --- | --- | --- |"
    );
    for m in &s.results {
        let _ = writeln!(
            r,
            "| {} | {:.1} | {:.1} ({:.1} to {:.1}) | {:.1} | {:.1} | {:.0} s | {:.0} |",
            method_label(&m.method),
            m.initial_return,
            m.final_return,
            m.final_range.0,
            m.final_range.1,
            m.late_return,
            m.mean_over_curve,
            m.wall_seconds,
            m.steps_per_second
        );
    }
    r.push('\n');
}

/// Who leads over the last quarter of training, by how much and whether the seeds settle it,
/// and who learns fastest; with one method, what it learned.
fn report_leader(r: &mut String, s: &MorphologySummary) {
    let mut sorted: Vec<&MethodResult> = s.results.iter().collect();
    sorted.sort_by(|a, b| b.late_return.total_cmp(&a.late_return));
    if sorted.len() >= 2 {
        let (a, b) = (sorted[0], sorted[1]);
        let gap = a.late_return - b.late_return;
        // Separated when the seed ranges of the final returns do not overlap.
        let separated = a.final_range.0 > b.final_range.1;
        let _ = writeln!(
            r,
            "{} leads {} by {:.1} in mean return over the last quarter of training ({:.1} vs \
             {:.1}; final {:.1} vs {:.1}); the seeds' final returns {}.\n",
            method_label(&a.method),
            method_label(&b.method),
            gap,
            a.late_return,
            b.late_return,
            a.final_return,
            b.final_return,
            if separated {
                "do not overlap"
            } else {
                "overlap, so the order is not settled by these seeds"
            }
        );
        let fast = s
            .results
            .iter()
            .max_by(|x, y| x.mean_over_curve.total_cmp(&y.mean_over_curve));
        if let Some(f) = fast {
            let _ = writeln!(
                r,
                "Learning speed (mean return over all evaluation points): {} is highest ({:.1}).\n",
                method_label(&f.method),
                f.mean_over_curve
            );
        }
    } else if let Some(a) = sorted.first() {
        let _ = writeln!(
            r,
            "Only {} ran: {:.1} before training, {:.1} over the last quarter ({:+.1}).\n",
            method_label(&a.method),
            a.initial_return,
            a.late_return,
            a.late_return - a.initial_return
        );
    }
}

/// Zero-shot with both MQL and TD3-context: what adaptation added (the same learner with and
/// without it) and the adaptations' mean ESS.
fn report_adaptation(r: &mut String, config: &MorphologyConfig, s: &MorphologySummary) {
    let get = |m: &str| s.results.iter().find(|x| x.method == m);
    if let (Some(a), Some(b)) = (get("mql"), get("td3-context"))
        && config.zero_shot()
    {
        let ad: Vec<f64> = s
            .jobs
            .iter()
            .flat_map(|j| j.adaptation.iter().skip(1).map(|a| a.ess))
            .collect();
        let _ = writeln!(
            r,
            "Adaptation: MQL (adapted copy) vs TD3-context (same learner, no adaptation): \
                 {:.1} vs {:.1} over the last quarter ({:+.1}); mean ESS of the meta-training \
                 weights {:.2} (lambda = 1 - ESS). The MQL paper found TD3-context competitive.\n",
            a.late_return,
            b.late_return,
            a.late_return - b.late_return,
            mean(&ad)
        );
    }
}

/// Whether this run agrees with the seed's claim, stated from the numbers (never tuned).
fn agreement(s: &MorphologySummary) -> String {
    let get = |m: &str| s.results.iter().find(|r| r.method == m);
    let (Some(mql), Some(ppo)) = (get("mql"), get("mtppo")) else {
        return "This run does not include both MQL and MT-PPO, so it cannot be compared with \
                the seed's claim."
            .into();
    };
    let mql_ahead = mql.late_return > ppo.late_return;
    let faster = mql.mean_over_curve > ppo.mean_over_curve;
    let claim_mql_wins = !(s.env == "ant" && s.experiment == "multitask");
    if claim_mql_wins {
        format!(
            "Agreement: {}. MQL {} MT-PPO over the last quarter ({:.1} vs {:.1}).",
            if mql_ahead { "yes" } else { "no" },
            if mql_ahead { "beats" } else { "does not beat" },
            mql.late_return,
            ppo.late_return
        )
    } else {
        let close = (mql.late_return - ppo.late_return).abs()
            <= 0.1 * mql.late_return.abs().max(ppo.late_return.abs());
        format!(
            "Agreement on \"about as good in the end\": {} (last quarter MQL {:.1}, MT-PPO {:.1}, \
             within 10 %: {}); on \"MT-PPO slower\": {} (mean over the curve MQL {:.1}, MT-PPO {:.1}).",
            if close { "yes" } else { "no" },
            mql.late_return,
            ppo.late_return,
            close,
            if faster { "yes" } else { "no" },
            mql.mean_over_curve,
            ppo.mean_over_curve
        )
    }
}

/// The study's figure: a finished study's curves from `curve.csv`, a running one's from its
/// cells; what the study draws when it finishes and what `metarl plot` redraws.
pub fn chart(dir: &Path) -> Result<LineChart> {
    let config = load_config(dir)?;
    let path = dir.join("curve.csv");
    if !path.exists() {
        return running_chart(dir, &config);
    }
    let t = figures::Table::read(&path)?;
    let methods = t.strings("method")?;
    let cols = [
        t.numbers("mean")?,
        t.numbers("min")?,
        t.numbers("max")?,
        t.numbers("std")?,
    ];
    let steps = t.numbers("env_steps")?;
    let mut curves: Vec<MethodCurve> = Vec::new();
    for (r, m) in methods.iter().enumerate() {
        if curves.last().is_none_or(|c| &c.method != m) {
            curves.push(MethodCurve {
                method: m.clone(),
                env_steps: Vec::new(),
                mean: Vec::new(),
                min: Vec::new(),
                max: Vec::new(),
                std: Vec::new(),
            });
        }
        let c = curves.last_mut().expect("just pushed");
        c.env_steps.push(steps[r] as u64);
        c.mean.push(cols[0][r]);
        c.min.push(cols[1][r]);
        c.max.push(cols[2][r]);
        c.std.push(cols[3][r]);
    }
    Ok(plot(&config, &curves))
}
