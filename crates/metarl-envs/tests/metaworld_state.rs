//! Meta-World's saved states (feature `mujoco`): a run checkpointed mid-episode resumes bit
//! for bit, in a fresh environment and in one built for another task; states saved before a
//! reset and damaged states behave as the `Env` contract says; a `VecEnv` of tasks gives the
//! same bits on one or two threads and resumes from its snapshot.
#![cfg(feature = "mujoco")]

use metarl_core::vec_env::{Actions, VecEnv};
use metarl_core::{ActionRef, Env, Task, rng_from};
use metarl_envs::metaworld::{MetaWorld, MetaWorldConfig};

fn env(task: &str) -> MetaWorld {
    MetaWorld::new(&MetaWorldConfig {
        task: task.into(),
        goal_observable: true,
        ..MetaWorldConfig::default()
    })
    .unwrap()
}

/// Seeded actions in [-1.2, 1.2] (beyond the box, so the clipping is exercised too), the
/// gripper closing and opening.
fn actions(n: usize, seed: u64) -> Vec<[f32; 4]> {
    let mut rng = rng_from(seed);
    (0..n)
        .map(|_| std::array::from_fn(|_| (2.4 * metarl_core::rng::unit_f64(&mut rng) - 1.2) as f32))
        .collect()
}

/// Everything a step shows, as bits: the float64 observation, the float32 one handed out,
/// the reward, the flags and every `info` value. Each action is added to a steer towards the
/// object (so the fingers meet it and the table, and contacts enter the state).
fn record(e: &mut MetaWorld, acts: &[[f32; 4]]) -> Vec<Vec<u64>> {
    acts.iter()
        .map(|noise| {
            let o = *e.observation_f64();
            let a: [f32; 4] = std::array::from_fn(|i| {
                let steer = if i < 3 {
                    100.0 * (o[4 + i] - o[i])
                } else {
                    0.0
                };
                (steer as f32).clamp(-1.0, 1.0) + 0.5 * noise[i]
            });
            let s = e.step_owned(ActionRef::Continuous(&a)).unwrap();
            let mut row: Vec<u64> = e.observation_f64().iter().map(|x| x.to_bits()).collect();
            row.extend(s.obs.iter().map(|x| u64::from(x.to_bits())));
            row.push(s.info.reward.to_bits());
            row.push(u64::from(s.info.truncated) + 2 * u64::from(s.info.success));
            row.extend(e.reward_terms().iter().map(|(_, v)| v.to_bits()));
            row
        })
        .collect()
}

#[test]
fn a_state_saved_mid_episode_resumes_bit_for_bit() {
    for task in ["push", "reach"] {
        let mut a = env(task);
        a.reset_owned(None).unwrap();
        record(&mut a, &actions(37, 1));
        let saved = a.save_state().unwrap();
        let after = actions(20, 2);
        let want = record(&mut a, &after);
        // A fresh env of the same task, and one built for the other task's scene.
        let other = if task == "push" { "reach" } else { "push" };
        for mut b in [env(task), env(other)] {
            b.load_state(&saved).unwrap();
            assert_eq!(b.task(), a.task(), "{task}");
            assert_eq!(b.steps(), Some(37), "{task}");
            assert_eq!(record(&mut b, &after), want, "{task}: resumed from {other}");
        }
        // Saving changes nothing: the source goes on as if it had not been saved.
        let mut c = env(task);
        c.reset_owned(None).unwrap();
        record(&mut c, &actions(37, 1));
        let again = c.save_state().unwrap();
        assert_eq!(
            again, saved,
            "{task}: the same history saves the same bytes"
        );
        assert_eq!(record(&mut c, &after), want, "{task}");
    }
}

#[test]
fn a_state_saved_before_reset_restores_the_task_and_no_episode() {
    let mut a = env("reach");
    let t = Task::MetaWorld {
        task: "push".into(),
        rand_vec: vec![0.05, 0.62, 0.02, -0.07, 0.85, 0.015],
    };
    a.set_task(&t).unwrap();
    let saved = a.save_state().unwrap();
    let mut b = env("reach");
    b.reset_owned(None).unwrap();
    b.load_state(&saved).unwrap();
    assert_eq!(b.task(), t);
    assert_eq!(b.steps(), None);
    let e = b
        .step_owned(ActionRef::Continuous(&[0.0; 4]))
        .unwrap_err()
        .to_string();
    assert!(e.contains("before reset"), "{e}");
}

#[test]
fn damaged_states_and_other_envs_states_are_refused() {
    let mut a = env("push");
    a.reset_owned(None).unwrap();
    let good = String::from_utf8(a.save_state().unwrap()).unwrap();
    let mut b = env("push");
    let e = b.load_state(b"{}").unwrap_err().to_string();
    assert!(e.contains("metaworld"), "{e}");
    let cut = good.replacen("\"physics\":[", "\"physics\":[1,", 1);
    let e = b.load_state(cut.as_bytes()).unwrap_err().to_string();
    assert!(e.contains("physics values"), "{e}");
    let other = good.replacen("\"task\":\"push\"", "\"task\":\"juggle\"", 1);
    let e = b.load_state(other.as_bytes()).unwrap_err().to_string();
    assert!(
        e.contains("juggle") && e.contains("push") && e.contains("reach"),
        "{e}"
    );
    let foreign = metarl_envs::registry::make("pendulum", &toml::Table::new())
        .unwrap()
        .save_state()
        .unwrap();
    let e = b.load_state(&foreign).unwrap_err().to_string();
    assert!(e.contains("pendulum"), "{e}");
}

/// Observations, rewards and flags of a `VecEnv` under `acts` (one row per copy and step),
/// as bits per step.
fn vec_steps(v: &mut VecEnv<MetaWorld>, acts: &[[f32; 4]]) -> Vec<Vec<u64>> {
    acts.chunks(v.num_envs())
        .map(|rows| {
            let flat: Vec<f32> = rows.iter().flatten().copied().collect();
            v.step(Actions::Continuous(&flat)).unwrap();
            let mut row: Vec<u64> = v.obs().iter().map(|x| u64::from(x.to_bits())).collect();
            row.extend(v.rewards().iter().map(|r| r.to_bits()));
            row.extend(v.truncated().iter().map(|&t| u64::from(t)));
            row
        })
        .collect()
}

fn vec_env(threads: usize) -> VecEnv<MetaWorld> {
    let mut v = VecEnv::from_fn(3, threads, |i| {
        MetaWorld::new(&MetaWorldConfig {
            task: ["push", "push", "reach"][i].into(),
            variation: i,
            max_episode_steps: 30,
            ..MetaWorldConfig::default()
        })
    })
    .unwrap();
    v.reset(7).unwrap();
    v
}

#[test]
fn a_vec_env_of_tasks_is_the_same_on_two_threads_and_resumes_from_a_snapshot() {
    // 70 steps of 30-step episodes: every copy resets twice on the way.
    let acts = actions(70 * 3, 5);
    let want = vec_steps(&mut vec_env(1), &acts);
    let mut two = vec_env(2);
    assert_eq!(vec_steps(&mut two, &acts[..45 * 3])[..], want[..45]);
    let snap = two.snapshot().unwrap();
    let mut fresh = vec_env(1);
    fresh.restore(&snap).unwrap();
    assert_eq!(vec_steps(&mut fresh, &acts[45 * 3..])[..], want[45..]);
}
