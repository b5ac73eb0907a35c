//! The project's seeds, in one place: every episode's scenario seed and the EV expert's
//! noise seed derive from a base seed by the `SplitMix64` finaliser, so the in-process
//! rollout, the evaluation and every node of a graph build the same episodes.

use crate::TaskType;

/// `SplitMix64` finaliser: a bijective mix of 64 bits.
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn type_code(t: TaskType) -> u64 {
    match t {
        TaskType::I => 1,
        TaskType::Ii => 2,
        TaskType::Iii => 3,
    }
}

/// The scenario seed of episode `index` of cell `(task_type, slot)` under `base_seed`.
pub fn scenario_seed(base_seed: u64, task_type: TaskType, slot: u8, index: u32) -> u64 {
    mix64(mix64(mix64(base_seed) ^ (type_code(task_type) << 8 | u64::from(slot))) ^ u64::from(index))
}

/// Noise seed of the EV's expert for a scenario seed (the OV's expert derives its own
/// from it: `seg_expert::ExpertPair::new`).
pub fn ego_noise_seed(scenario_seed: u64) -> u64 {
    mix64(scenario_seed ^ 0x45_56)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference values of `SplitMix64` (seed 0: the first outputs of the generator
    /// `z += golden; mix(z)` are the finaliser of 0, golden, 2 golden, ...), and the
    /// seeds of the project's committed runs stay what they were.
    #[test]
    fn splitmix_reference_values_and_stable_seeds() {
        assert_eq!(mix64(0), 0xE220_A839_7B1D_CDAF);
        assert_eq!(mix64(0x9E37_79B9_7F4A_7C15), 0x6E78_9E6A_A1B9_65F4);
        // Distinct cells and indices give distinct seeds.
        let a = scenario_seed(1, TaskType::I, 15, 0);
        assert_ne!(a, scenario_seed(1, TaskType::Ii, 15, 0));
        assert_ne!(a, scenario_seed(1, TaskType::I, 16, 0));
        assert_ne!(a, scenario_seed(1, TaskType::I, 15, 1));
        assert_ne!(a, scenario_seed(2, TaskType::I, 15, 0));
        assert_ne!(ego_noise_seed(a), a);
        // The held-out evaluation's first type i episode at S16 (seed base
        // `seg_policy::eval::EVAL_SEED`), as its rendered PNGs name it.
        assert_eq!(scenario_seed(4_996_252_631_287_463_937, TaskType::I, 16, 0), 5_270_745_138_800_249_891);
    }
}
