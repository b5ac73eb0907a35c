//! The behaviour policy of the dataset (paper eq. 3): the expert's proposal `a~_t` is
//! projected onto the action grid to `a*`; with probability `epsilon` per tick the executed
//! action is a uniform random grid action `a'` instead.
//!
//! Every tick draws the same two random numbers (the coin and the random index) whether
//! or not the coin comes up, so the noise pattern of a seed does not depend on what the
//! expert proposes: same seed, same sequence of noise flags and random actions.
//!
//! [`HoldNoise`] (off unless configured; not the paper's) adds a second kind: with
//! probability `rate` per tick a burst starts in which the action executed at its first
//! tick is executed again for `ticks` ticks in all, whatever the expert proposes, as a
//! driver who reacts late. Uniform random actions average out within a few ticks; a
//! held action carries the car on, past a cusp or towards a wall, and the expert's
//! proposals after the burst are its answers to the states a late reaction leads to
//! (issue 14: the learned policies' forward leg at S16 ends in the end wall). It draws a
//! third number per tick only when configured, so without it every seed's noise is the
//! same as before, bit for bit.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use seg_world::Action;
use seg_world::grid::ActionGrid;
use serde::{Deserialize, Serialize};

/// Errors of the behaviour policy.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NoiseError {
    #[error("epsilon must be in [0, 1], got {0}")]
    Epsilon(f64),
    #[error("hold noise: rate must be in [0, 1] and ticks at least 1, got rate {rate}, ticks {ticks}")]
    Hold { rate: f64, ticks: u32 },
}

/// Bursts of a held action (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HoldNoise {
    /// Probability per tick, outside a burst, that one starts.
    pub rate: f64,
    /// Ticks of a burst, its first included (at least 1).
    pub ticks: u32,
}

impl HoldNoise {
    pub fn validate(&self) -> Result<(), NoiseError> {
        if (0.0..=1.0).contains(&self.rate) && self.ticks >= 1 {
            Ok(())
        } else {
            Err(NoiseError::Hold { rate: self.rate, ticks: self.ticks })
        }
    }
}

/// What the behaviour policy chose in one tick.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Selection {
    /// The continuous proposal `a~_t`.
    pub proposal: Action,
    /// Grid index of `a*`, the projection of the proposal.
    pub expert_index: u16,
    /// `a*`.
    pub expert_action: Action,
    /// Grid index of the executed action.
    pub executed_index: u16,
    /// The executed action (`a*`, or the random `a'` when `noise`).
    pub executed: Action,
    /// Whether the random action replaced `a*`.
    pub noise: bool,
}

/// Epsilon-greedy noise over the action grid, seeded.
#[derive(Clone, Debug)]
pub struct BehaviourPolicy {
    grid: ActionGrid,
    epsilon: f64,
    rng: ChaCha8Rng,
    hold: Option<HoldNoise>,
    /// The held action's grid index and ticks of its burst still to come.
    burst: Option<(u16, u32)>,
}

impl BehaviourPolicy {
    /// A policy with noise probability `epsilon` in `[0, 1]`, seeded with `seed`.
    pub fn new(grid: ActionGrid, epsilon: f64, seed: u64) -> Result<Self, NoiseError> {
        if !(0.0..=1.0).contains(&epsilon) {
            return Err(NoiseError::Epsilon(epsilon));
        }
        Ok(Self { grid, epsilon, rng: ChaCha8Rng::seed_from_u64(seed), hold: None, burst: None })
    }

    /// This policy with bursts of held actions ([`HoldNoise`]) on top of the epsilon
    /// noise.
    pub fn with_hold(mut self, hold: HoldNoise) -> Result<Self, NoiseError> {
        hold.validate()?;
        self.hold = Some(hold);
        Ok(self)
    }

    pub fn epsilon(&self) -> f64 {
        self.epsilon
    }

    pub fn grid(&self) -> &ActionGrid {
        &self.grid
    }

    /// Projects `proposal` and applies the noise (draws from the generator every tick).
    pub fn select(&mut self, proposal: Action) -> Selection {
        self.select_masked(proposal, true)
    }

    /// As [`BehaviourPolicy::select`], but the random action is only used when
    /// `allow_noise` (e.g. not while holding still for the other car, if so configured).
    /// Draws from the generator either way, so the noise pattern stays aligned with ticks.
    pub fn select_masked(&mut self, proposal: Action, allow_noise: bool) -> Selection {
        let coin: f64 = self.rng.random();
        let n = self.grid.len() as u16;
        let random_index: u16 = self.rng.random_range(0..n);
        let Some(hold) = self.hold else {
            return self.apply(proposal, allow_noise && coin < self.epsilon, random_index);
        };
        let burst_coin: f64 = self.rng.random();
        if !allow_noise {
            self.burst = None;
            return self.apply(proposal, false, random_index);
        }
        if let Some((index, left)) = self.burst {
            self.burst = (left > 1).then(|| (index, left - 1));
            let mut sel = self.apply(proposal, true, index);
            sel.noise = sel.executed_index != sel.expert_index;
            return sel;
        }
        let sel = self.apply(proposal, coin < self.epsilon, random_index);
        if burst_coin < hold.rate && hold.ticks > 1 {
            self.burst = Some((sel.executed_index, hold.ticks - 1));
        }
        sel
    }

    fn apply(&self, proposal: Action, noise: bool, random_index: u16) -> Selection {
        let (expert_index, expert_action) = self.grid.project(proposal);
        let (executed_index, executed) = if noise {
            (random_index, self.grid.action(random_index).unwrap_or(expert_action))
        } else {
            (expert_index, expert_action)
        };
        Selection { proposal, expert_index, expert_action, executed_index, executed, noise }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_sequence_and_rate_near_epsilon() {
        let grid = ActionGrid::default();
        let mut a = BehaviourPolicy::new(grid, 0.2, 7).expect("policy");
        let mut b = BehaviourPolicy::new(grid, 0.2, 7).expect("policy");
        let mut c = BehaviourPolicy::new(grid, 0.2, 8).expect("policy");
        let prop = Action::new(0.33, -0.41, 0.9);
        let mut noisy = 0;
        let mut differs = false;
        let mut hits = vec![0u32; grid.len()];
        let n = 20_000;
        for _ in 0..n {
            let x = a.select(prop);
            let y = b.select(prop);
            let z = c.select(prop);
            assert_eq!(x, y);
            differs |= x != z;
            let want = [0.4, -0.4, 1.0];
            assert!(x.expert_action.to_array().iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-12));
            assert_eq!(grid.action(x.expert_index), Some(x.expert_action));
            assert_eq!(grid.action(x.executed_index), Some(x.executed));
            if x.noise {
                noisy += 1;
                hits[usize::from(x.executed_index)] += 1;
            } else {
                assert_eq!((x.executed_index, x.executed), (x.expert_index, x.expert_action));
            }
        }
        assert!(differs, "another seed gives another sequence");
        let rate = f64::from(noisy) / f64::from(n);
        assert!((rate - 0.2).abs() < 0.015, "noise rate {rate}");
        // Uniform over the grid: every action drawn, none far above its share (~16.5).
        assert!(hits.iter().all(|&h| h > 0 && h < 50), "{hits:?}");
    }

    #[test]
    fn zero_epsilon_never_explores_and_bad_epsilon_is_rejected() {
        let grid = ActionGrid::default();
        let mut p = BehaviourPolicy::new(grid, 0.0, 1).expect("policy");
        for k in 0..1000 {
            let s = p.select(Action::new(-1.0, (k as f64 / 500.0) - 1.0, -1.0));
            assert!(!s.noise && s.executed == s.expert_action);
        }
        assert_eq!(BehaviourPolicy::new(grid, 1.5, 1).err(), Some(NoiseError::Epsilon(1.5)));
        assert!(BehaviourPolicy::new(grid, f64::NAN, 1).is_err());
    }

    #[test]
    fn noise_pattern_does_not_depend_on_the_proposals() {
        let grid = ActionGrid::default();
        let mut a = BehaviourPolicy::new(grid, 0.3, 42).expect("policy");
        let mut b = BehaviourPolicy::new(grid, 0.3, 42).expect("policy");
        for k in 0..500 {
            let x = a.select(Action::new(1.0, 0.0, 1.0));
            let y = b.select(Action::new(-0.2, (k as f64).sin(), -1.0));
            assert_eq!(x.noise, y.noise);
            if x.noise {
                assert_eq!(x.executed_index, y.executed_index);
            }
        }
    }

    #[test]
    fn a_burst_executes_its_first_action_for_its_ticks_then_follows_the_expert() {
        let grid = ActionGrid::default();
        let hold = HoldNoise { rate: 1.0, ticks: 4 };
        let mut p = BehaviourPolicy::new(grid, 0.0, 3).expect("policy").with_hold(hold).expect("hold");
        // Proposals that change every tick: a burst starts at every tick outside one.
        let props: Vec<Action> =
            (0..12).map(|k| Action::new(1.0 - 0.2 * k as f64, 0.1 * k as f64 - 0.5, 1.0)).collect();
        let sels: Vec<Selection> = props.iter().map(|&a| p.select(a)).collect();
        for (k, s) in sels.iter().enumerate() {
            let first = k - k % 4;
            assert_eq!(s.executed, sels[first].expert_action, "tick {k} executes tick {first}'s a*");
            assert_eq!(s.expert_action, grid.project(props[k]).1, "the label stays the expert's");
            assert_eq!(s.noise, s.executed_index != s.expert_index);
        }
        assert!(sels[1].noise && !sels[0].noise && !sels[4].noise);
        // Noise not allowed (waiting): the burst ends at once.
        let mut q = BehaviourPolicy::new(grid, 0.0, 3).expect("policy").with_hold(hold).expect("hold");
        q.select(props[0]);
        let s = q.select_masked(props[1], false);
        assert_eq!(s.executed, s.expert_action);
        let s = q.select(props[2]);
        assert_eq!(s.executed, s.expert_action, "a new burst starts from the expert's action");
    }

    #[test]
    fn bursts_start_at_their_rate_and_bad_settings_are_refused() {
        let grid = ActionGrid::default();
        let hold = HoldNoise { rate: 0.05, ticks: 6 };
        let mut a = BehaviourPolicy::new(grid, 0.2, 9).expect("policy").with_hold(hold).expect("hold");
        let mut b = BehaviourPolicy::new(grid, 0.2, 9).expect("policy").with_hold(hold).expect("hold");
        let (mut held, n) = (0u32, 40_000);
        let mut last = None;
        for k in 0..n {
            let prop = Action::new(((k as f64) * 0.37).sin(), ((k as f64) * 0.11).cos(), 1.0);
            let x = a.select(prop);
            assert_eq!(x, b.select(prop), "same seed, same bursts");
            if last == Some(x.executed_index) && x.executed_index != x.expert_index {
                held += 1;
            }
            last = Some(x.executed_index);
        }
        // A burst every ~1 / 0.05 + 5 ticks holds 5 ticks after its first: ~20 % of ticks.
        let share = f64::from(held) / f64::from(n);
        assert!((0.12..0.28).contains(&share), "held share {share}");
        for bad in [
            HoldNoise { rate: 1.5, ticks: 3 },
            HoldNoise { rate: 0.1, ticks: 0 },
            HoldNoise { rate: f64::NAN, ticks: 2 },
        ] {
            assert!(BehaviourPolicy::new(grid, 0.2, 1).expect("policy").with_hold(bad).is_err(), "{bad:?}");
        }
    }
}
