//! Spot claims in dead-end spurs: a vehicle enters a dead-end aisle only holding a claim on a free spot in it far
//! enough in to be seen in time, and gives the claim back when it parks elsewhere, turns round or re-claims.

use glam::DVec2;

use super::{SpotState, World};

impl<'a> World<'a> {
    /// Claims the free spot of dead-end aisle `a` with the best utility for `vi` (none when all are taken).
    pub(super) fn claim_spur_spot(&mut self, vi: usize, a: usize) {
        self.release_claim(vi);
        if let Some(id) = self.spur_claim_candidate(vi, a) {
            self.spots[id as usize - 1] = SpotState::Claimed(self.vehicles[vi].id);
            self.vehicles[vi].claim = Some(id);
        }
    }

    /// The spot `vi` would claim in dead-end aisle `a`: the free one (not claimed, not rejected) with the best
    /// utility among those far enough ahead to be seen and reached in time.
    pub(super) fn spur_claim_candidate(&self, vi: usize, a: usize) -> Option<u32> {
        let v = &self.vehicles[vi];
        // Only spots still ahead when the vehicle is already driving along the aisle.
        let here = self
            .layout
            .aisle_at(v.center(), DVec2::from_angle(v.kin.heading))
            .filter(|(k, _, _)| *k == a);
        // Not yet in it: measured from its open end (a spot right at the entry is passed before it is seen).
        let aisle = &self.layout.aisles[a];
        let (sign, from) = match here {
            Some((_, sign, along)) => (sign, along),
            None if aisle.dead_start => (-1.0, aisle.length),
            None => (1.0, 0.0),
        };
        let ahead = |id: u32| {
            self.layout
                .spot(id)
                .is_some_and(|info| (info.along - from) * sign >= 12.0)
        };
        let best = self.layout.aisles[a]
            .spots
            .iter()
            .filter(|&&id| self.spots[id as usize - 1] == SpotState::Free && !v.rejected.contains(&id) && ahead(id))
            .filter_map(|&id| self.layout.spot(id).map(|info| (self.utility(v, info), id)))
            .max_by(|x, y| x.0.total_cmp(&y.0).then(y.1.cmp(&x.1)));
        best.map(|(_, id)| id)
    }

    /// Gives `vi`'s claimed spot back.
    pub(super) fn release_claim(&mut self, vi: usize) {
        let v = &mut self.vehicles[vi];
        if let Some(id) = v.claim.take() {
            if self.spots[id as usize - 1] == SpotState::Claimed(v.id) {
                self.spots[id as usize - 1] = SpotState::Free;
            }
        }
    }

    /// True when spot `id` is free, or claimed by the vehicle with id `vid`.
    pub(super) fn free_for(&self, id: u32, vid: u64) -> bool {
        match self.spots[id as usize - 1] {
            SpotState::Free => true,
            SpotState::Claimed(c) => c == vid,
            _ => false,
        }
    }
}
