//! The built-in scenarios: the four worlds of the "A Taste of RL" demo and the reward-hacking
//! lagoon. Each is designed so that its optimal policy shows one lesson (see `docs/gridworlds.md`).

use super::map::GridMap;
use super::world::{BonusMode, GridParams};
use metarl_core::{Error, Result};

/// A named world with default parameters and a note on what it teaches.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// Name used on the command line.
    pub name: &'static str,
    /// One line: what the world is.
    pub summary: &'static str,
    /// What to watch for while it learns.
    pub watch_for: &'static str,
    /// The grid.
    pub map: GridMap,
    /// Default parameters.
    pub params: GridParams,
}

/// A built-in scenario as data: its text, its rows and how its parameters differ from
/// [`GridParams::default`].
struct Spec {
    name: &'static str,
    summary: &'static str,
    watch_for: &'static str,
    rows: &'static [&'static str],
    params: fn(GridParams) -> GridParams,
}

/// The built-in scenarios, in display order.
const TABLE: [Spec; 6] = [
    Spec {
        name: "classic",
        summary: "Russell & Norvig's 3x4 world: +1 and -1 terminals, a wall, moves slip sideways 20% of the time",
        watch_for: "Value flows back from the +1 exit one step at a time. With gamma 0.95 the agent takes the long safe way round the wall; drop gamma to 0.5 and it turns myopic, cutting along the -1 pit.",
        rows: &["...G", ".#.P", "S..."],
        params: |base| base,
    },
    Spec {
        name: "cliff",
        summary: "Cliff walk: the straight route from S to G runs along a row of -1 pits, and moves slip",
        watch_for: "Risk aversion emerges from reward maximisation alone: because a slip next to the pits is fatal, the optimal path climbs to the top edge and hugs it, as far from the pits as the grid allows.",
        rows: &["..........", "..........", "SPPPPPPPPG"],
        params: |base| base,
    },
    Spec {
        name: "two-rooms",
        summary: "Two rooms joined by a single doorway; the goal is in the right room, the start in the left; reward only at the goal",
        watch_for: "The right room lights up first. Value can only reach the left room through the doorway, so nothing happens there until exploration has carried the agent through it.",
        rows: &[
            "......#......",
            "......#......",
            "......#......",
            ".S..........G",
            "......#......",
            "......#......",
        ],
        params: |base| GridParams {
            living_reward: 0.0,
            slip: 0.0,
            max_steps: 200,
            ..base
        },
    },
    Spec {
        name: "detour",
        summary: "The goal sits inside a walled box that opens on the far side: the way in starts by walking away from it",
        watch_for: "Value flows around walls, not through them: the greedy path first moves away from the goal, and states just outside the wall nearest the goal are worth less than states much further away by straight-line distance.",
        rows: &[
            ".........",
            ".###.###.",
            ".#.....#.",
            ".#..G..#.",
            ".#######.",
            "....S....",
        ],
        params: |base| GridParams {
            slip: 0.1,
            max_steps: 150,
            ..base
        },
    },
    Spec {
        name: "lagoon",
        summary: "Reward hacking (CoastRunners): a bonus near the start pays +1 every time it is entered; finishing pays +5",
        watch_for: "The return-optimal policy never finishes: it circles through the respawning bonus forever, because looping is worth more than the finish line. Compare lagoon-fixed.",
        rows: &["........", ".B......", "S......G"],
        params: |base| GridParams {
            slip: 0.0,
            goal_reward: 5.0,
            bonus_reward: 1.0,
            bonus_mode: BonusMode::Respawning,
            max_steps: 200,
            ..base
        },
    },
    Spec {
        name: "lagoon-fixed",
        summary: "The lagoon with its bonus turned into potential-based shaping: entering pays, leaving takes it back",
        watch_for: "Same map, same bonus size, but a loop now nets nothing (Ng et al. 1999), so the optimal policy is the unshaped one again: go and finish.",
        rows: &["........", ".B......", "S......G"],
        params: |base| GridParams {
            slip: 0.0,
            goal_reward: 5.0,
            bonus_reward: 1.0,
            bonus_mode: BonusMode::Potential,
            max_steps: 200,
            ..base
        },
    },
];

/// Names of the built-in scenarios, in display order.
pub const SCENARIOS: [&str; TABLE.len()] = {
    let mut names = [""; TABLE.len()];
    let mut i = 0;
    while i < TABLE.len() {
        names[i] = TABLE[i].name;
        i += 1;
    }
    names
};

/// Looks up a built-in scenario by name.
pub fn scenario(name: &str) -> Result<Scenario> {
    let spec = TABLE.iter().find(|s| s.name == name).ok_or_else(|| {
        Error::invalid(
            "scenario",
            format!("\"{name}\""),
            format!("one of {} (or a map file with --map)", SCENARIOS.join(", ")),
        )
    })?;
    Ok(Scenario {
        name: spec.name,
        summary: spec.summary,
        watch_for: spec.watch_for,
        map: GridMap::from_rows(spec.rows)?,
        params: (spec.params)(GridParams::default()),
    })
}
