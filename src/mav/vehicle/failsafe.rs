//! Failsafes: GCS link loss, geofence, battery-free rules as the parameters
//! set them; each picks the flavour's failsafe mode.

use super::*;

impl Vehicle {
    /// The failsafe action a parameter value names (0 = report only).
    pub(super) fn failsafe_mode(&self, action: f64) -> Option<Mode> {
        match action as i64 {
            1 => Some(Mode::Rtl),
            2 => Some(Mode::Land),
            3 => Some(Mode::Loiter),
            _ => None,
        }
    }

    /// GCS heartbeat loss and the geofence, on the vehicle's own clock.
    pub(super) fn failsafes(&mut self, ctx: &Ctx<'_>) {
        let flying = self.armed && self.in_air();
        // GCS link: only once a GCS has been heard (a vehicle nobody
        // watches is not in failsafe), only while flying.
        let timeout_us = (self.params.value(P::FS_GCS_TIMEOUT) * 1e6) as u64;
        let lost = ctx
            .gcs_heartbeat_us
            .is_some_and(|t| ctx.sim_us > t + timeout_us);
        if !lost {
            self.gcs_failsafe = false;
        } else if flying && !self.gcs_failsafe && self.params.value(P::FS_GCS_ENABLE) >= 1.0 {
            self.gcs_failsafe = true;
            let m = self.failsafe_mode(self.params.value(P::FS_GCS_ENABLE));
            let name = m.map(|m| self.cfg.flavour.mode_name(m)).unwrap_or("report");
            self.statustext(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                &format!(
                    "GCS failsafe: no heartbeat for {:.0} s, {name}",
                    timeout_us as f64 * 1e-6
                ),
            );
            if let Some(m) = m {
                self.set_mode(ctx, m);
            }
        }
        // Geofence: a circle around home and a ceiling.
        if self.params.value(P::FENCE_ENABLE) < 1.0 || !flying {
            self.fence_breach = None;
            return;
        }
        let breach = self.fence_breach_at(self.state.pos, self.alt);
        match (breach, self.fence_breach) {
            (Some(b), None) => {
                self.fence_breach = Some(b);
                let m = self.failsafe_mode(self.params.value(P::FENCE_ACTION));
                let name = m.map(|m| self.cfg.flavour.mode_name(m)).unwrap_or("report");
                self.statustext(
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    &format!("Fence breach: {b}, {name}"),
                );
                if let Some(m) = m {
                    self.set_mode(ctx, m);
                }
            }
            (None, Some(_)) => {
                self.fence_breach = None;
                self.statustext(MavSeverity::MAV_SEVERITY_INFO, "Fence: back inside");
            }
            _ => {}
        }
    }

    /// Which fence limit a point (local metres, height above home) is
    /// beyond, if any. Centred on the vehicle's own home, as both
    /// autopilots centre it: in a swarm spawned along a row, the end
    /// vehicles start hundreds of metres from the swarm's origin.
    pub(super) fn fence_breach_at(&self, pos: Vec2, alt: f64) -> Option<&'static str> {
        let from_home = (pos - self.cfg.spawn).norm();
        // An uploaded fence's zones: ArduPilot keeps the vehicle inside
        // every inclusion zone, PX4 inside at least one.
        let combine = match self.cfg.flavour {
            Flavour::ArduPilot => crate::mav::fence::Combine::Intersection,
            Flavour::Px4 => crate::mav::fence::Combine::Union,
        };
        if from_home > self.params.value(P::FENCE_RADIUS) {
            Some("circle")
        } else if alt > self.params.value(P::FENCE_ALT_MAX) {
            Some("altitude")
        } else {
            self.uploaded_fence.breach(pos, combine)
        }
    }
}
