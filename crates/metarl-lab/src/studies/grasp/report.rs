//! What the study reports: `summary.json`'s records, the figure, the report's claims beside
//! ours, and `report.md`.

use super::config::{GraspConfig, Method, ReportFigures};
use super::fairness::Fairness;
use crate::figures::{self, XAxis};
use crate::studies::finetune::{SUCCESS_THRESHOLD, fmt_iter};
use metarl_core::Result;
use metarl_draw::plot::{LineChart, Series};
use metarl_meta::Counts;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The study's own figure, in its folder (its SVG beside it).
pub const FIGURE: &str = "success_vs_iteration.png";

/// One method's figures in `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MethodSummary {
    /// Short name.
    pub method: String,
    /// The report's name.
    pub label: String,
    /// Pre-training wall-clock seconds per seed.
    pub pretrain_seconds_per_seed: Vec<f64>,
    /// Pre-training work, all seeds.
    pub pretrain_counts: Counts,
    /// Pre-training work per seed.
    pub pretrain_counts_per_seed: Vec<Counts>,
    /// Fine-tuning work, all seeds and targets.
    pub finetune_counts: Counts,
    /// Env steps of pre-training and fine-tuning.
    pub total_env_steps: u64,
    /// Optimiser steps of pre-training (inner PPO minibatches and outer steps) and
    /// fine-tuning (PPO minibatches).
    pub total_gradient_steps: u64,
    /// Mean evaluated success before fine-tuning.
    pub success_at_0: f64,
    /// Mean evaluated success after the first PPO iteration.
    pub success_at_1: f64,
    /// First iteration at which the mean curve reaches 80 %.
    pub iterations_to_80: Option<usize>,
    /// The same per seed.
    pub iterations_to_80_per_seed: Vec<Option<usize>>,
    /// Mean success at the last iteration.
    pub final_success: f64,
    /// Lowest and highest per-seed final success.
    pub final_success_seed_range: (f64, f64),
    /// Fingerprints of the fine-tuning starts per seed (the random theta for `random`).
    pub theta_fingerprints: Vec<String>,
    /// The report's figures for this method.
    pub report: ReportFigures,
}

/// A row of the pre-training time table (the report's Table 2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TimeRow {
    /// Method.
    pub method: String,
    /// Our mean wall-clock seconds of one pre-training (one seed).
    pub seconds: f64,
    /// The report's minutes.
    pub report_minutes: f64,
    /// Report time / ours.
    pub times_faster: f64,
}

/// A row of the iterations-to-80 % table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IterationsRow {
    /// Method.
    pub method: String,
    /// Ours (mean curve); `None`: not reached within the budget.
    pub iterations_to_80: Option<usize>,
    /// Ours per seed.
    pub per_seed: Vec<Option<usize>>,
    /// The report's.
    pub report: Option<u32>,
    /// Our success after one PPO iteration.
    pub success_at_1: f64,
    /// The report's.
    pub report_success_at_1: Option<f64>,
}

/// A claim of the report and whether our run agrees.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Claim {
    /// The claim.
    pub claim: String,
    /// What the report has.
    pub report: String,
    /// What we have.
    pub ours: String,
    /// `Some(true)` agrees, `Some(false)` disagrees, `None`: cannot tell (e.g. neither curve
    /// reached 80 % within the budget).
    pub agrees: Option<bool>,
}

/// `summary.json` of a grasp-reach run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GraspSummary {
    /// `grasp-reach`.
    pub study: String,
    /// Preset.
    pub preset: String,
    /// Seeds.
    pub seeds: Vec<u64>,
    /// Meta-training targets.
    pub train_targets: usize,
    /// Fine-tuning targets.
    pub test_targets: usize,
    /// Meta-iterations per meta-learner and seed.
    pub pretrain_iterations: u64,
    /// PPO iterations per fine-tuning run.
    pub finetune_iterations: usize,
    /// Env steps per PPO iteration (inner loops and fine-tuning alike).
    pub samples_per_iteration: u64,
    /// Threshold of the iterations-to-80 % figures.
    pub threshold: f64,
    /// Multi-headed Reptile's N (its final N with a growing schedule).
    pub mh_heads: usize,
    /// What "success rate" means.
    pub success_measure: String,
    /// Per method, in table order (maml, reptile, mh-reptile, random).
    pub methods: Vec<MethodSummary>,
    /// The report's Table 2 beside ours.
    pub pretrain_time_table: Vec<TimeRow>,
    /// Iterations to 80 % (and success at iteration 1), ours and the report's.
    pub iterations_to_80_table: Vec<IterationsRow>,
    /// The report's claims, agreed or not.
    pub claims: Vec<Claim>,
    /// The fairness rules checked.
    pub fairness: Fairness,
    /// Wall-clock seconds of all pre-training.
    pub pretrain_seconds: f64,
    /// Wall-clock seconds of fine-tuning.
    pub finetune_seconds: f64,
    /// Wall-clock seconds of the whole study.
    pub wall_seconds: f64,
    /// Worker threads.
    pub threads: usize,
    /// The run folder.
    pub run_dir: PathBuf,
}

/// The report's Figure 2: mean success over test targets and seeds per PPO iteration, one line
/// per method with its min-max band over seeds, from the curves of `curve.csv`
/// ([`crate::figures`] reads them back).
pub fn plot(curves: &[figures::Curve], config: &GraspConfig) -> LineChart {
    LineChart {
        title: format!(
            "Reach: PPO fine-tuning on {} test targets ({} preset)",
            config.test_targets().map_or(0, |t| t.len()),
            config.preset
        ),
        x_label: "PPO iteration".into(),
        y_label: "success rate".into(),
        caption: format!(
            "Success rate of the deterministic policy, mean over the test targets and {} seeds; \
             band: min-max over seeds. Dashed: the 80 % success threshold.",
            config.seeds.len()
        ),
        series: curves
            .iter()
            .map(|c| Series {
                name: Method::ALL
                    .iter()
                    .find(|m| m.name() == c.method)
                    .map_or(c.method.clone(), |m| m.label().into()),
                x: c.x.clone(),
                mean: c.mean.clone(),
                lo: c.lo.clone(),
                hi: c.hi.clone(),
            })
            .collect(),
        x_range: Some((0.0, config.finetune.iterations as f64)),
        y_range: Some((0.0, 1.0)),
        h_lines: vec![(SUCCESS_THRESHOLD, "80 %".into())],
        ..LineChart::default()
    }
}

/// `None` (not reached) sorts after every iteration count.
pub(super) fn reached_before(a: Option<usize>, b: Option<usize>) -> Option<bool> {
    match (a, b) {
        (Some(x), Some(y)) => Some(x < y),
        (Some(_), None) => Some(true),
        (None, Some(_)) => Some(false),
        (None, None) => None,
    }
}

fn pct(v: f64) -> String {
    format!("{:.0} %", 100.0 * v)
}

/// The four methods' records, by name, with the fine-tuning budget (for an iteration count
/// that was not reached).
struct Records<'a> {
    maml: &'a MethodSummary,
    rep: &'a MethodSummary,
    mh: &'a MethodSummary,
    rnd: &'a MethodSummary,
    budget: usize,
}

impl<'a> Records<'a> {
    fn of(s: &'a GraspSummary) -> Self {
        let get = |m: Method| &s.methods[Method::ALL.iter().position(|x| *x == m).unwrap_or(0)];
        Records {
            maml: get(Method::Maml),
            rep: get(Method::Reptile),
            mh: get(Method::MhReptile),
            rnd: get(Method::Random),
            budget: s.finetune_iterations,
        }
    }

    /// `x`'s iterations to 80 %, or that it did not reach it.
    fn it(&self, x: &MethodSummary) -> String {
        match x.iterations_to_80 {
            Some(i) => i.to_string(),
            None => format!("not reached in {}", self.budget),
        }
    }
}

/// The report's claims, each with our figures and whether they agree.
pub fn claims(s: &GraspSummary) -> Vec<Claim> {
    let m = Records::of(s);
    let mut out = random_init_claims(&m);
    out.extend(mh_reptile_claims(&m));
    if s.preset == "paper" {
        // At the report's own sizes only (the other presets pre-train for fewer iterations).
        out.push(Claim {
            claim: "MAML and Reptile reach 80 % within 100 PPO iterations".into(),
            report: "within 100".into(),
            ours: format!("{} / {}", m.it(m.maml), m.it(m.rep)),
            agrees: Some(
                m.maml.iterations_to_80.is_some_and(|i| i <= 100)
                    && m.rep.iterations_to_80.is_some_and(|i| i <= 100),
            ),
        });
    }
    out.extend(time_claims(&m, s));
    out
}

/// The meta-learners against random init: ahead at iteration 1, at 80 % sooner.
fn random_init_claims(m: &Records<'_>) -> Vec<Claim> {
    let rnd = m.rnd;
    let mut out = Vec::new();
    for x in [m.maml, m.rep] {
        out.push(Claim {
            claim: format!("{} is ahead of random init at PPO iteration 1", x.label),
            report: "about 40 % vs poor".into(),
            ours: format!("{} vs {}", pct(x.success_at_1), pct(rnd.success_at_1)),
            agrees: Some(x.success_at_1 > rnd.success_at_1),
        });
    }
    for x in [m.maml, m.rep, m.mh] {
        let r = x.report.iterations_to_80.unwrap_or(0);
        out.push(Claim {
            claim: format!(
                "{} reaches 80 % in fewer PPO iterations than random init",
                x.label
            ),
            report: format!("{r} vs 225"),
            ours: format!("{} vs {}", m.it(x), m.it(rnd)),
            agrees: reached_before(x.iterations_to_80, rnd.iterations_to_80),
        });
    }
    out
}

/// Multi-headed Reptile against MAML and Reptile: slower to 80 %, lower at iteration 1.
fn mh_reptile_claims(m: &Records<'_>) -> [Claim; 2] {
    let (maml, rep, mh) = (m.maml, m.rep, m.mh);
    // Slower than both: each of MAML and Reptile reaches 80 % first.
    let slower = |x: &MethodSummary| reached_before(x.iterations_to_80, mh.iterations_to_80);
    [
        Claim {
            claim: "multi-headed Reptile is slower to 80 % than MAML and Reptile".into(),
            report: "150 vs 100".into(),
            ours: format!("{} vs {} / {}", m.it(mh), m.it(maml), m.it(rep)),
            agrees: match (slower(maml), slower(rep)) {
                (Some(a), Some(b)) => Some(a && b),
                (Some(false), None) | (None, Some(false)) => Some(false),
                _ => None,
            },
        },
        Claim {
            claim: "multi-headed Reptile starts below MAML and Reptile (iteration 1)".into(),
            report: "poor vs about 40 %".into(),
            ours: format!(
                "{} vs {} / {}",
                pct(mh.success_at_1),
                pct(maml.success_at_1),
                pct(rep.success_at_1)
            ),
            agrees: Some(mh.success_at_1 < maml.success_at_1.min(rep.success_at_1)),
        },
    ]
}

/// Pre-training times (the report's Table 2): Reptile against MAML, multi-headed Reptile
/// against Reptile (with the heads and threads that explain it).
fn time_claims(m: &Records<'_>, s: &GraspSummary) -> [Claim; 2] {
    let (maml, rep, mh) = (m.maml, m.rep, m.mh);
    let secs = |x: &MethodSummary| mean(&x.pretrain_seconds_per_seed);
    [
        Claim {
            claim: "Reptile pre-trains several times faster than MAML".into(),
            report: "13.5 / 2.1 min = 6.4x".into(),
            ours: format!(
                "{:.2} / {:.2} s = {:.1}x",
                secs(maml),
                secs(rep),
                secs(maml) / secs(rep)
            ),
            agrees: Some(secs(maml) / secs(rep) > 2.0),
        },
        Claim {
            claim: "multi-headed Reptile pre-trains in time comparable to Reptile (parallel heads)"
                .into(),
            report: "2.6 vs 2.1 min = 1.2x".into(),
            // N heads are N times Reptile's work; parallel workers hide it only with N of them.
            ours: format!(
                "{:.2} vs {:.2} s = {:.1}x ({} heads on {} threads)",
                secs(mh),
                secs(rep),
                secs(mh) / secs(rep),
                s.mh_heads,
                s.threads
            ),
            agrees: Some(secs(mh) / secs(rep) < 2.0),
        },
    ]
}

/// `report.md`: the settings, the tables beside the report's, the fairness record and the
/// verdicts.
pub(super) fn report(config: &GraspConfig, s: &GraspSummary) -> String {
    let mut r = String::new();
    report_settings(&mut r, config, s);
    report_iterations(&mut r, s);
    report_times(&mut r, s);
    report_work(&mut r, s);
    report_claims(&mut r, s);
    r
}

/// The title, what ran and with which settings, and the figure.
fn report_settings(r: &mut String, config: &GraspConfig, s: &GraspSummary) {
    let p = &config.pretrain;
    let _ = writeln!(r, "# grasp-reach ({} preset)\n", s.preset);
    let _ = writeln!(
        r,
        "The Team Grasp report's study on the Panda reach arm: first-order MAML, Reptile and \
         multi-headed Reptile meta-trained for {} iterations on the {} `{}` targets, then each \
         learned initialisation and the random one they all started from fine-tuned with PPO \
         for {} iterations on each of the {} `{}` targets, seeds {:?}.\n",
        s.pretrain_iterations,
        s.train_targets,
        config.train_tasks,
        s.finetune_iterations,
        s.test_targets,
        config.test_tasks,
        s.seeds
    );
    let _ = writeln!(
        r,
        "PPO (every method, fine-tuning and inner loops): {} samples per iteration ({} env \
         copies x {} steps), {} epochs, {} minibatches, learning rate {} (inner loops {}), \
         entropy {}, value coefficient {}, hidden {:?}. MAML: {} inner iteration(s), task batch \
         {}, Adam meta lr {}. Reptile: k = {}, one task, outer step {:?} (meta lr {}). \
         Multi-headed Reptile: k = {}, N = {}{}, outer step {:?} (meta lr {}).\n",
        s.samples_per_iteration,
        config.num_envs,
        config.ppo.num_steps,
        config.ppo.update_epochs,
        config.ppo.num_minibatches,
        config.ppo.learning_rate,
        p.inner_learning_rate,
        config.ppo.ent_coef,
        config.ppo.vf_coef,
        config.ppo.hidden,
        p.maml.inner_iterations,
        p.maml.task_batch,
        p.maml.meta_lr,
        p.reptile.inner_iterations,
        p.reptile.outer,
        p.reptile.meta_lr,
        p.mh_reptile.inner_iterations,
        p.mh_reptile.heads,
        if p.mh_reptile.ramp {
            " (growing from 1)"
        } else {
            ""
        },
        p.mh_reptile.outer,
        p.mh_reptile.meta_lr,
    );
    let _ = writeln!(r, "Success rate: {}.\n", s.success_measure);
    let _ = writeln!(
        r,
        "![success vs iteration](success_vs_iteration.png) ([SVG](success_vs_iteration.svg))\n"
    );
}

/// Iterations to 80 % success beside the report's Figure 2.
fn report_iterations(r: &mut String, s: &GraspSummary) {
    let _ = writeln!(r, "## Iterations to 80 % success\n");
    let _ = writeln!(
        r,
        "| method | ours (mean curve) | ours per seed | report (Figure 2) | success at iteration 0 / 1 (ours) | at iteration 1 (report) |\n| --- | --- | --- | --- | --- | --- |"
    );
    for (row, m) in s.iterations_to_80_table.iter().zip(&s.methods) {
        let per: Vec<String> = row.per_seed.iter().map(|v| fmt_iter(*v)).collect();
        let _ = writeln!(
            r,
            "| {} | {} | {} | {} | {} / {} | {} |",
            m.label,
            fmt_iter(row.iterations_to_80),
            per.join(", "),
            row.report.map_or_else(
                || "-".into(),
                |v| format!("{v}{}", if v == 100 { " (\"within 100\")" } else { "" })
            ),
            pct(m.success_at_0),
            pct(row.success_at_1),
            row.report_success_at_1.map_or_else(
                || "poor (no figure)".into(),
                |v| format!("about {}", pct(v))
            )
        );
    }
    let _ = writeln!(r);
}

/// Pre-training time beside the report's Table 2.
fn report_times(r: &mut String, s: &GraspSummary) {
    let _ = writeln!(r, "## Pre-training time (the report's Table 2)\n");
    let _ = writeln!(
        r,
        "| method | ours, one pre-training (mean over seeds) | report | report / ours |\n| --- | --- | --- | --- |"
    );
    for t in &s.pretrain_time_table {
        let label = Method::ALL
            .iter()
            .find(|m| m.name() == t.method)
            .map_or(t.method.as_str(), |m| m.label());
        let _ = writeln!(
            r,
            "| {label} | {:.2} s | {} min | {:.0}x |",
            t.seconds, t.report_minutes, t.times_faster
        );
    }
    let _ = writeln!(
        r,
        "\nOurs on {} threads of this machine; the report's on its own hardware with Ray \
         workers.\n",
        s.threads
    );
}

/// Work per method and the fairness rules checked.
fn report_work(r: &mut String, s: &GraspSummary) {
    let _ = writeln!(r, "## Work per method (fairness: counted, not assumed)\n");
    let _ = writeln!(
        r,
        "| method | pre-training env steps | pre-training PPO minibatches | outer steps | outer gradients | fine-tuning env steps | fine-tuning minibatches |\n| --- | --- | --- | --- | --- | --- | --- |"
    );
    for m in &s.methods {
        let (pc, fc) = (m.pretrain_counts, m.finetune_counts);
        let _ = writeln!(
            r,
            "| {} | {} | {} | {} | {} | {} | {} |",
            m.label,
            pc.env_steps,
            pc.inner_gradient_steps,
            pc.outer_steps,
            pc.gradient_evaluations,
            fc.env_steps,
            fc.inner_gradient_steps
        );
    }
    let _ = writeln!(
        r,
        "\nFairness rules checked in code (a violation stops the study):\n"
    );
    for rule in &s.fairness.rules {
        let _ = writeln!(r, "- **{}**: {}.", rule.rule, rule.checked);
    }
    let _ = writeln!(
        r,
        "- Random initialisation per seed (fingerprints): {}.\n",
        s.seeds
            .iter()
            .zip(&s.fairness.initial_fingerprints)
            .map(|(s, f)| format!("{s}: `{f}`"))
            .collect::<Vec<_>>()
            .join(", ")
    );
}

/// The report's claims beside ours, and what the run cost.
fn report_claims(r: &mut String, s: &GraspSummary) {
    let _ = writeln!(r, "## Where we agree and disagree with the report\n");
    let _ = writeln!(
        r,
        "| claim | report | ours | verdict |\n| --- | --- | --- | --- |"
    );
    for c in &s.claims {
        let verdict = match c.agrees {
            Some(true) => "agrees",
            Some(false) => "**disagrees**",
            None => "cannot tell",
        };
        let _ = writeln!(r, "| {} | {} | {} | {verdict} |", c.claim, c.report, c.ours);
    }
    let disagree = s.claims.iter().filter(|c| c.agrees == Some(false)).count();
    let _ = writeln!(
        r,
        "\n{} of {} claims agree, {} disagree, {} cannot be told from this run. Nothing was tuned \
         to match the report: the hyper-parameters are the report's (or, for `quick`, its sizes \
         shortened), and the verdicts are computed from the curves above.",
        s.claims.iter().filter(|c| c.agrees == Some(true)).count(),
        s.claims.len(),
        disagree,
        s.claims.iter().filter(|c| c.agrees.is_none()).count()
    );
    if s.preset != "paper" {
        let _ = writeln!(
            r,
            "\nThe `{}` preset pre-trains for {} iterations instead of 250 and fine-tunes for {} \
             instead of 400, so absolute iteration counts and times are not the report's; the \
             `paper` preset is the like-for-like comparison.",
            s.preset, s.pretrain_iterations, s.finetune_iterations
        );
    }
    let _ = writeln!(
        r,
        "\nWall time: {:.1} s ({:.1} s pre-training, {:.1} s fine-tuning) on {} threads. \
         Per-iteration meta-training figures are in `pretrain.csv`, every fine-tuning point in \
         `metrics.csv`, the aggregated curves in `curve.csv`.",
        s.wall_seconds, s.pretrain_seconds, s.finetune_seconds, s.threads
    );
}

/// Mean of `v` (0 for an empty list).
pub(super) fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// The study's figure from its folder's `config.toml` and `curve.csv` (x in fine-tuning
/// iterations, or env steps per target): what the study draws when it finishes and what
/// `metarl plot` redraws.
pub fn chart(dir: &Path, x: XAxis) -> Result<LineChart> {
    let config: GraspConfig = figures::load(dir, "grasp-reach study")?;
    let mut curves =
        figures::read_curves(&dir.join("curve.csv"), "iteration", "seed_min", "seed_max")?;
    let mut chart = plot(&curves, &config);
    if x == XAxis::Steps {
        let per = (config.num_envs * config.ppo.num_steps) as f64;
        figures::to_steps(&mut curves, per);
        chart = plot(&curves, &config);
        chart.x_label = "fine-tuning env steps (per target)".into();
        chart.x_range = Some((0.0, config.finetune.iterations as f64 * per));
    }
    Ok(chart)
}
