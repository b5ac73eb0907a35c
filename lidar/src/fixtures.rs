//! Deterministic worlds for tests and benchmarks: the lot with cars parked exactly at
//! slot centres. (The seeded scenarios with pose jitter belong to `seg-world`.)

use seg_world::{Lot, LotConfig, Obb, SimError, VehicleParams, World};

/// The footprint of a car parked nose-in exactly at the centre of slot `slot`.
pub fn parked_footprint(lot: &Lot, params: &VehicleParams, slot: u8) -> Result<Obb, SimError> {
    let s = lot.slot(slot)?;
    Ok(params.footprint(&params.rear_axle_from_center(&s.center)))
}

/// `lot` with a car (of `params`) in every slot not listed in `empty_slots`.
pub fn parked_world(lot: Lot, params: &VehicleParams, empty_slots: &[u8]) -> Result<World, SimError> {
    let mut parked = Vec::new();
    for s in lot.slots() {
        if !empty_slots.contains(&s.index) {
            parked.push((s.index, parked_footprint(&lot, params, s.index)?));
        }
    }
    Ok(World::new(lot, &parked))
}

/// The default lot with default cars in every slot but `empty_slots`.
pub fn default_world(empty_slots: &[u8]) -> Result<World, SimError> {
    parked_world(Lot::new(LotConfig::default())?, &VehicleParams::default(), empty_slots)
}
