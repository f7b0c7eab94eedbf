//! How close a learned Q-table is to the exact answer: the gridworld lab's learning curves and
//! the browser demo's live readout both measure a table with one [`Judge`].

use super::solve::{Solution, SolveMethod, optimal_action_mask, solve};
use metarl_core::tabular::TabularMdp;

/// Precomputed comparison of a Q-table against the exact solution.
pub struct Judge {
    sol: Solution,
    mask: Vec<Vec<bool>>,
    nonterminal: Vec<usize>,
    n_actions: usize,
}

impl Judge {
    /// Solves the MDP once (value iteration).
    pub fn new<M: TabularMdp>(mdp: &M) -> Self {
        let sol = solve(mdp, SolveMethod::ValueIteration);
        let mask = optimal_action_mask(mdp, &sol);
        let nonterminal = (0..mdp.n_states())
            .filter(|s| !mdp.is_terminal(*s))
            .collect();
        Judge {
            sol,
            mask,
            nonterminal,
            n_actions: mdp.n_actions(),
        }
    }

    /// The exact solution.
    pub fn solution(&self) -> &Solution {
        &self.sol
    }

    /// max |Q - Q*| over non-terminal pairs.
    pub fn q_error(&self, q: &[f64]) -> f64 {
        let na = self.n_actions;
        let mut m: f64 = 0.0;
        for &s in &self.nonterminal {
            for a in 0..na {
                m = m.max((q[s * na + a] - self.sol.q[s * na + a]).abs());
            }
        }
        m
    }

    /// (agreement fraction, worst regret) of a greedy policy.
    pub fn policy_quality(&self, policy: &[usize]) -> (f64, f64) {
        let na = self.n_actions;
        let mut good = 0;
        let mut regret: f64 = 0.0;
        for &s in &self.nonterminal {
            if self.mask[s][policy[s]] {
                good += 1;
            }
            regret = regret.max(self.sol.v[s] - self.sol.q[s * na + policy[s]]);
        }
        (good as f64 / self.nonterminal.len().max(1) as f64, regret)
    }
}
