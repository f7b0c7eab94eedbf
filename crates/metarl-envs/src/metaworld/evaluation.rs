//! Meta-World's evaluation protocol (`metaworld/evaluation.py`, `metalearning_evaluation`):
//! for each of `num_evals` rounds, every slot (`envs_per_task` per test task, as Meta-World's
//! vector of `meta_batch_size` environments) gets a variation of its task, the agent
//! starts from its meta-learned point, adapts for `adaptation_episodes` episodes per slot
//! (`adaptation_steps` times), then is evaluated: all slots step together, an episode ends
//! at its first success or at the time limit, and each task's success rate counts the first
//! `evaluation_episodes` of its episodes to end. A task's result is the mean over rounds; the
//! overall one the mean over tasks.
//!
//! Differences from Meta-World's code, none of which changes what is measured: the slots
//! step one after another instead of in a Gymnasium vector env (the order in which episodes
//! end is the same: by step, then by slot); which variation a slot gets is drawn from
//! metarl's seeded stream (Meta-World shuffles with its vector env's NumPy generator).

use super::MetaWorld;
use metarl_core::rng::below;
use metarl_core::{ActionRef, Env, Error, Result, Task, derive_seed, rng_from};

/// The protocol's counts, Meta-World's defaults by default.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Protocol {
    /// Rounds of adaptation and evaluation (`num_evals`, 10).
    pub num_evals: usize,
    /// Adaptation phases per round (`adaptation_steps`, 1).
    pub adaptation_steps: usize,
    /// Episodes per slot in each adaptation phase (`adaptation_episodes`, 10).
    pub adaptation_episodes: usize,
    /// Episodes counted per task in each evaluation (`evaluation_episodes`, 3).
    pub evaluation_episodes: usize,
    /// Slots per task (`meta_batch_size / number of tasks`: 20 / 5 = 4 for ML10's test
    /// tasks, 20 for ML1).
    pub envs_per_task: usize,
    /// Whether observations show the goal (false in Meta-World's ML benchmarks).
    pub goal_observable: bool,
}

impl Default for Protocol {
    fn default() -> Self {
        Protocol {
            num_evals: 10,
            adaptation_steps: 1,
            adaptation_episodes: 10,
            evaluation_episodes: 3,
            envs_per_task: 4,
            goal_observable: false,
        }
    }
}

/// What Meta-World's protocol asks of a meta-learner, slot by slot (each slot adapts on its
/// own variation; an agent keeps one adapted state per slot).
pub trait MetaAgent {
    /// Back to the meta-learned starting point, for every slot (`init`).
    fn init(&mut self, slots: usize);
    /// An action while adapting (`adapt_action`).
    fn adapt_action(&mut self, slot: usize, obs: &[f32], action: &mut [f32]);
    /// The transition that followed it (`step(timestep)`).
    fn observe(&mut self, slot: usize, transition: Transition<'_>);
    /// Updates every slot's state from what it observed (`adapt`).
    fn adapt(&mut self);
    /// An action when evaluated (`eval_action`).
    fn eval_action(&mut self, slot: usize, obs: &[f32], action: &mut [f32]);
}

/// One adaptation transition.
#[derive(Clone, Copy, Debug)]
pub struct Transition<'a> {
    /// Observation before the action.
    pub obs: &'a [f32],
    /// The action.
    pub action: &'a [f32],
    /// The reward.
    pub reward: f64,
    /// Observation after it.
    pub next_obs: &'a [f32],
    /// The episode ended at the time limit.
    pub truncated: bool,
}

/// The protocol's result.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    /// Success rate per test task, in the order the tasks first appear.
    pub per_task: Vec<(String, f64)>,
    /// The mean over tasks.
    pub success_rate: f64,
    /// Mean return of the counted evaluation episodes.
    pub mean_return: f64,
    /// Environment steps taken (adaptation and evaluation).
    pub steps: u64,
}

/// Runs the protocol for `agent` on `tasks` (a benchmark's test variations), drawing each
/// slot's variation from a stream seeded with `seed`.
pub fn evaluate(
    agent: &mut dyn MetaAgent,
    tasks: &[Task],
    protocol: &Protocol,
    seed: u64,
) -> Result<Report> {
    let groups = group_by_task(tasks)?;
    if protocol.envs_per_task == 0 || protocol.evaluation_episodes == 0 || protocol.num_evals == 0 {
        return Err(Error::invalid(
            "protocol",
            format!("{protocol:?}"),
            "at least one round, one evaluation episode and one slot per task",
        ));
    }
    let slots = groups.len() * protocol.envs_per_task;
    let mut envs: Vec<MetaWorld> = Vec::with_capacity(slots);
    for (name, _) in &groups {
        for _ in 0..protocol.envs_per_task {
            envs.push(MetaWorld::new(&super::MetaWorldConfig {
                task: name.clone(),
                goal_observable: protocol.goal_observable,
                ..Default::default()
            })?);
        }
    }
    let mut rng = rng_from(derive_seed(seed, &[0x4d57]));
    let mut rates = vec![0.0; groups.len()];
    let (mut ret_sum, mut ret_n, mut steps) = (0.0, 0usize, 0u64);
    for _ in 0..protocol.num_evals {
        for (g, (_, variations)) in groups.iter().enumerate() {
            for s in 0..protocol.envs_per_task {
                let t = &variations[below(&mut rng, variations.len())];
                envs[g * protocol.envs_per_task + s].set_task(t)?;
            }
        }
        agent.init(slots);
        for _ in 0..protocol.adaptation_steps {
            steps += adapt_phase(agent, &mut envs, protocol.adaptation_episodes)?;
            agent.adapt();
        }
        let round = eval_phase(agent, &mut envs, protocol, groups.len())?;
        steps += round.steps;
        for (g, wins) in round.successes.iter().enumerate() {
            rates[g] += *wins as f64 / protocol.evaluation_episodes as f64;
        }
        ret_sum += round.returns;
        ret_n += groups.len() * protocol.evaluation_episodes;
    }
    let per_task: Vec<(String, f64)> = groups
        .iter()
        .zip(&rates)
        .map(|((name, _), r)| (name.clone(), r / protocol.num_evals as f64))
        .collect();
    let success_rate = per_task.iter().map(|(_, r)| r).sum::<f64>() / per_task.len() as f64;
    Ok(Report {
        per_task,
        success_rate,
        mean_return: ret_sum / ret_n as f64,
        steps,
    })
}

/// The variations of each task, tasks in order of first appearance.
fn group_by_task(tasks: &[Task]) -> Result<Vec<(String, Vec<Task>)>> {
    let mut groups: Vec<(String, Vec<Task>)> = Vec::new();
    for t in tasks {
        let Task::MetaWorld { task, .. } = t else {
            return Err(Error::Usage(format!(
                "Meta-World evaluation takes Meta-World tasks; got {}",
                t.describe()
            )));
        };
        match groups.iter_mut().find(|(n, _)| n == task) {
            Some((_, v)) => v.push(t.clone()),
            None => groups.push((task.clone(), vec![t.clone()])),
        }
    }
    if groups.is_empty() {
        return Err(Error::Usage("Meta-World evaluation: no test tasks".into()));
    }
    Ok(groups)
}

/// `episodes` adaptation episodes in every slot; returns the steps taken.
fn adapt_phase(agent: &mut dyn MetaAgent, envs: &mut [MetaWorld], episodes: usize) -> Result<u64> {
    let mut steps = 0;
    let (mut obs, mut next, mut act) = (vec![0.0f32; 39], vec![0.0f32; 39], [0.0f32; 4]);
    for (slot, env) in envs.iter_mut().enumerate() {
        for _ in 0..episodes {
            env.reset(None, &mut obs)?;
            loop {
                agent.adapt_action(slot, &obs, &mut act);
                let info = env.step(ActionRef::Continuous(&act), &mut next)?;
                steps += 1;
                agent.observe(
                    slot,
                    Transition {
                        obs: &obs,
                        action: &act,
                        reward: info.reward,
                        next_obs: &next,
                        truncated: info.truncated,
                    },
                );
                std::mem::swap(&mut obs, &mut next);
                if info.done() {
                    break;
                }
            }
        }
    }
    Ok(steps)
}

/// One evaluation: the counted successes per task, the counted episodes' summed return.
struct EvalRound {
    successes: Vec<usize>,
    returns: f64,
    steps: u64,
}

/// All slots step together; an episode ends at its first success (Meta-World turns
/// `terminate_on_success` on) or its time limit; each task counts its first
/// `evaluation_episodes` finished episodes.
fn eval_phase(
    agent: &mut dyn MetaAgent,
    envs: &mut [MetaWorld],
    protocol: &Protocol,
    tasks: usize,
) -> Result<EvalRound> {
    let per = protocol.envs_per_task;
    let want = protocol.evaluation_episodes;
    let mut obs: Vec<Vec<f32>> = vec![vec![0.0; 39]; envs.len()];
    let mut ret = vec![0.0; envs.len()];
    for (env, o) in envs.iter_mut().zip(obs.iter_mut()) {
        env.reset(None, o)?;
    }
    let (mut counted, mut wins) = (vec![0usize; tasks], vec![0usize; tasks]);
    let (mut returns, mut steps) = (0.0, 0u64);
    let mut act = [0.0f32; 4];
    while counted.iter().any(|&c| c < want) {
        for (slot, env) in envs.iter_mut().enumerate() {
            agent.eval_action(slot, &obs[slot], &mut act);
            let info = env.step(ActionRef::Continuous(&act), &mut obs[slot])?;
            steps += 1;
            ret[slot] += info.reward;
            if info.success || info.truncated {
                let g = slot / per;
                if counted[g] < want {
                    counted[g] += 1;
                    wins[g] += usize::from(info.success);
                    returns += ret[slot];
                }
                ret[slot] = 0.0;
                env.reset(None, &mut obs[slot])?;
            }
        }
    }
    Ok(EvalRound {
        successes: wins,
        returns,
        steps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metaworld::benchmarks;

    /// Moves the hand towards a fixed point and never learns.
    struct Fixed;

    impl MetaAgent for Fixed {
        fn init(&mut self, _: usize) {}
        fn adapt_action(&mut self, _: usize, _: &[f32], a: &mut [f32]) {
            a.copy_from_slice(&[0.0, 0.0, 0.0, -1.0]);
        }
        fn observe(&mut self, _: usize, _: Transition<'_>) {}
        fn adapt(&mut self) {}
        fn eval_action(&mut self, _: usize, obs: &[f32], a: &mut [f32]) {
            a.copy_from_slice(&[0.0, 0.0, 0.0, -1.0]);
            let _ = obs;
        }
    }

    #[test]
    fn a_policy_that_stands_still_never_succeeds_and_steps_are_counted() {
        let tasks = benchmarks::ml1("reach", 0).unwrap().test;
        let p = Protocol {
            num_evals: 1,
            adaptation_steps: 1,
            adaptation_episodes: 1,
            evaluation_episodes: 2,
            envs_per_task: 2,
            goal_observable: false,
        };
        let r = evaluate(&mut Fixed, &tasks, &p, 3).unwrap();
        assert_eq!(r.per_task.len(), 1);
        assert_eq!(r.success_rate, 0.0);
        // Two slots adapt one 500-step episode each, then both run one 500-step episode.
        assert_eq!(r.steps, 4 * 500);
    }

    /// Steers the hand to the goal the observation shows.
    struct Steer;

    impl MetaAgent for Steer {
        fn init(&mut self, _: usize) {}
        fn adapt_action(&mut self, s: usize, obs: &[f32], a: &mut [f32]) {
            self.eval_action(s, obs, a);
        }
        fn observe(&mut self, _: usize, _: Transition<'_>) {}
        fn adapt(&mut self) {}
        fn eval_action(&mut self, _: usize, obs: &[f32], a: &mut [f32]) {
            for i in 0..3 {
                a[i] = ((obs[36 + i] - obs[i]) * 20.0).clamp(-1.0, 1.0);
            }
            a[3] = -1.0;
        }
    }

    #[test]
    fn steering_to_a_visible_goal_always_succeeds_and_episodes_end_at_success() {
        let tasks = benchmarks::ml1("reach", 0).unwrap().test;
        let p = Protocol {
            num_evals: 2,
            adaptation_steps: 1,
            adaptation_episodes: 1,
            evaluation_episodes: 3,
            envs_per_task: 2,
            goal_observable: true,
        };
        let r = evaluate(&mut Steer, &tasks, &p, 3).unwrap();
        assert_eq!(r.per_task, vec![("reach".to_string(), 1.0)]);
        // Successful episodes end early: far fewer than the 2 x (2 + 2) x 500 steps of
        // full-length episodes.
        assert!(r.steps < 2 * 4 * 500, "{}", r.steps);
    }
}
