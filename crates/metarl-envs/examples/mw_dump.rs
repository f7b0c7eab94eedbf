//! Dev tool (not documented): `mw_dump TASK SEED VARIATION ACTIONS.json` prints ML1 training
//! variation VARIATION of TASK for SEED (goal observable), the reset observation, then one JSON
//! line per action: reward, observation, info. Used by the Meta-World parity harness.
use metarl_core::{ActionRef, Env};
use metarl_envs::metaworld::{MetaWorld, MetaWorldConfig, benchmarks};
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (task, seed, k) = (
        &args[1],
        args[2].parse::<u32>().unwrap(),
        args[3].parse::<usize>().unwrap(),
    );
    let t = benchmarks::ml1(task, seed).unwrap().train[k].clone();
    let cfg = MetaWorldConfig {
        task: task.clone(),
        goal_observable: true,
        ..Default::default()
    };
    let mut env = MetaWorld::new(&cfg).unwrap();
    env.set_task(&t).unwrap();
    println!("{}", serde_json::to_string(&t).unwrap());
    let mut obs = vec![0f32; 39];
    env.reset(None, &mut obs).unwrap();
    println!("{:?}", env.observation_f64().to_vec());
    let actions: Vec<Vec<f32>> =
        serde_json::from_str(&std::fs::read_to_string(&args[4]).unwrap()).unwrap();
    let t0 = std::time::Instant::now();
    for a in &actions {
        let s = env.step(ActionRef::Continuous(a), &mut obs).unwrap();
        let info: serde_json::Map<String, serde_json::Value> = env
            .evaluation()
            .terms()
            .iter()
            .map(|(k, v)| (k.to_string(), (*v).into()))
            .collect();
        println!(
            "{}",
            serde_json::json!({"reward": s.reward, "obs": env.observation_f64().to_vec(), "info": info})
        );
    }
    eprintln!(
        "steps/s {:.0}",
        actions.len() as f64 / t0.elapsed().as_secs_f64()
    );
}
