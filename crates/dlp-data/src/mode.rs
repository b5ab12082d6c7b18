//! `get_inst_mode`: whether an instance is parked, incoming, outgoing or unclear, with the toolkit's rule order.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::lot::Lot;
use crate::token::{AgentToken, InstanceToken};
use crate::types::Instance;
use crate::{Result, Scene};

/// The toolkit's instance modes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InstanceMode {
    /// Static inside a parking area.
    Parked,
    /// Heading for a spot (or came in through the entrance).
    Incoming,
    /// Has been in a parking area (or will leave through the entrance).
    Outgoing,
    /// None of the above.
    Unclear,
}

impl InstanceMode {
    /// The toolkit's string.
    pub fn as_str(self) -> &'static str {
        match self {
            InstanceMode::Parked => "parked",
            InstanceMode::Incoming => "incoming",
            InstanceMode::Outgoing => "outgoing",
            InstanceMode::Unclear => "unclear",
        }
    }
}

impl fmt::Display for InstanceMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Per-instance facts the rules test.
struct Flags {
    in_area: bool,
    entering: bool,
    leaving: bool,
}

fn flags(lot: &Lot, i: &Instance) -> Flags {
    let in_entrance = lot.inside_entrance(i.coords_m);
    Flags {
        in_area: lot.inside_parking_area(i.coords_m),
        entering: in_entrance && i.heading_rad < 0.0,
        leaving: in_entrance && i.heading_rad > 0.0,
    }
}

/// The rules in the toolkit's order: (1) strictly inside a parking area's bounding box and slower than the
/// threshold → parked; (2) inside an area now or at any past instance → outgoing; (3) now or at any future
/// instance → incoming; (4) inside the entrance area with heading < 0 now or in the past → incoming; (5) inside
/// the entrance with heading > 0 now or in the future → outgoing; else unclear.
fn decide(parked_now: bool, past_area: bool, future_area: bool, entered: bool, will_leave: bool) -> InstanceMode {
    if parked_now {
        InstanceMode::Parked
    } else if past_area {
        InstanceMode::Outgoing
    } else if future_area || entered {
        InstanceMode::Incoming
    } else if will_leave {
        InstanceMode::Outgoing
    } else {
        InstanceMode::Unclear
    }
}

impl Scene {
    /// `get_inst_mode(inst, static_thres)` on `lot` (the toolkit walks the agent's chain both ways on every call;
    /// use [`Scene::agent_modes`] for a whole track in linear time). Unlike the toolkit, nothing is mutated.
    pub fn inst_mode(&self, inst: InstanceToken, lot: &Lot, static_threshold_mps: f64) -> Result<InstanceMode> {
        let cur = self.instance(inst)?;
        let now = flags(lot, cur);
        let (mut past_area, mut entered) = (now.in_area, now.entering);
        let mut p = self.prev_instance(cur);
        while let Some(i) = p.filter(|_| !(past_area && entered)) {
            let f = flags(lot, i);
            past_area |= f.in_area;
            entered |= f.entering;
            p = self.prev_instance(i);
        }
        let (mut future_area, mut will_leave) = (now.in_area, now.leaving);
        let mut n = self.next_instance(cur);
        while let Some(i) = n.filter(|_| !(future_area && will_leave)) {
            let f = flags(lot, i);
            future_area |= f.in_area;
            will_leave |= f.leaving;
            n = self.next_instance(i);
        }
        let parked_now = now.in_area && cur.speed_mps < static_threshold_mps;
        Ok(decide(parked_now, past_area, future_area, entered, will_leave))
    }

    /// The mode of every instance of an agent's chain, in chain order, in O(n): equal to calling
    /// [`Scene::inst_mode`] on each.
    pub fn agent_modes(
        &self,
        agent: AgentToken,
        lot: &Lot,
        static_threshold_mps: f64,
    ) -> Result<Vec<(InstanceToken, InstanceMode)>> {
        let chain = self.agent_instances(agent)?;
        let f: Vec<Flags> = chain.iter().map(|i| flags(lot, i)).collect();
        let n = f.len();
        let mut future_area = vec![false; n + 1];
        let mut will_leave = vec![false; n + 1];
        for k in (0..n).rev() {
            future_area[k] = future_area[k + 1] || f[k].in_area;
            will_leave[k] = will_leave[k + 1] || f[k].leaving;
        }
        let (mut past_area, mut entered) = (false, false);
        let mut out = Vec::with_capacity(n);
        for (k, inst) in chain.iter().enumerate() {
            past_area |= f[k].in_area;
            entered |= f[k].entering;
            let parked_now = f[k].in_area && inst.speed_mps < static_threshold_mps;
            out.push((
                inst.token,
                decide(parked_now, past_area, future_area[k], entered, will_leave[k]),
            ));
        }
        Ok(out)
    }
}
