//! Engaging and handing back: the start command (formation or mission),
//! the flavour's mode sequence, rejoining after a restart, release.

use super::*;

impl AgentLink {
    /// Hands the vehicle back before we stop (shutdown): it holds position
    /// in its own loiter mode instead of waiting out the setpoint failsafe.
    pub fn release(&mut self) {
        if self.engaged && self.setpoint_mode() {
            let p = match self.flavour {
                Some(Flavour::Px4) => [1.0, 4.0, 3.0], // AUTO.LOITER
                _ => [1.0, 5.0, 0.0],                  // LOITER
            };
            tracing::info!(
                sysid = self.sysid,
                "agent stopping: vehicle to its loiter mode"
            );
            self.command(
                MavCmd::MAV_CMD_DO_SET_MODE,
                [p[0], p[1], p[2], 0.0, 0.0, 0.0, 0.0],
            );
        }
        self.engaged = false;
    }

    /// Starts the formation now: the stored mission if there is one (way
    /// 2, or way 3 with FORM_CENTRE = 1), else the FORM_ID library
    /// formation (way 1). Err is the reason to refuse.
    pub fn start(&mut self, now_us: u64) -> Result<(), String> {
        let t = self
            .vehicle_time_ms(now_us)
            .ok_or("no LOCAL_POSITION_NED from the vehicle yet")?;
        let from = if self.missions.items.is_empty() {
            None
        } else {
            Some(0)
        };
        let wait = if from.is_some() {
            (self.params.value(P::FORM_ASSEMBLE).max(0.0) * 1e6) as u64
        } else {
            0
        };
        let st = Started {
            epoch_us: self.clock_us(t) + wait,
            unix: self.unix_offset_us.is_some(),
            mission_from: from,
        };
        self.start_at(st)
    }

    /// Builds the target of a start (new, or restored from the state file).
    pub(super) fn start_at(&mut self, st: Started) -> Result<(), String> {
        let shape = || -> Result<(Arc<Formation>, usize), String> {
            let id = self.params.value(P::FORM_ID);
            let f = if id < 0.0 {
                self.default_formation.clone()
            } else {
                self.library
                    .formations
                    .get(id as usize)
                    .cloned()
                    .ok_or(format!("no FORM_ID {id} in the library"))?
            };
            let slot = self.params.value(P::FORM_SLOT) as usize;
            if slot >= f.vehicles {
                return Err(format!(
                    "{} has {} slots, FORM_SLOT is {slot}",
                    f.name, f.vehicles
                ));
            }
            Ok((f, slot))
        };
        let target = match st.mission_from {
            None => {
                let (f, slot) = shape()?;
                Target::Formation {
                    f,
                    slot,
                    origin: Vec2::new(
                        self.params.value(P::FORM_ORIG_N),
                        self.params.value(P::FORM_ORIG_E),
                    ),
                    epoch_us: st.epoch_us,
                }
            }
            Some(from) => {
                let needs_geo = self
                    .missions
                    .items
                    .iter()
                    .any(|it| mission::is_global(it.frame));
                let geo = self.geo;
                if needs_geo && geo.is_none() {
                    return Err("no HOME_POSITION from the vehicle yet (global waypoints)".into());
                }
                let here = self.seen.map(|s| s.pos).unwrap_or_default();
                let to_local = |it: &MISSION_ITEM_INT_DATA| {
                    if mission::is_global(it.frame) {
                        if it.x == 0 && it.y == 0 {
                            return here;
                        }
                        geo.expect("checked above")
                            .to_local(it.x as f64 * 1e-7, it.y as f64 * 1e-7)
                    } else {
                        Vec2::new(it.x as f64 * 1e-4, it.y as f64 * 1e-4)
                    }
                };
                let Some(PathPlan {
                    points,
                    items,
                    speed,
                    ..
                }) = plan_path(
                    &self.missions.items,
                    from,
                    self.flavour == Some(Flavour::ArduPilot),
                    self.params.value(P::MPC_XY_CRUISE),
                    to_local,
                    |it| it.z as f64,
                )
                else {
                    return Err("the stored mission has no waypoint".into());
                };
                let shape = if self.params.value(P::FORM_CENTRE) >= 1.0 {
                    Some(shape()?)
                } else {
                    None
                };
                let motion = path_motion(&self.params);
                Target::path(points, items, speed, motion, st.epoch_us, shape)
            }
        };
        tracing::info!(
            sysid = self.sysid,
            epoch_us = st.epoch_us,
            unix = st.unix,
            mission = ?st.mission_from,
            "formation started"
        );
        self.target = Some(target);
        self.started = Some(st);
        self.engaged = true;
        self.in_mode_seen = false;
        self.mode_retry_us = MODE_RETRY_US;
        self.last_mode_request_us = None;
        self.dirty = true;
        Ok(())
    }

    /// A restored start, once the vehicle's Unix time (and home, for
    /// global waypoints) is known.
    pub(super) fn try_rejoin(&mut self) {
        let Some(st) = self.rejoin else { return };
        if self.unix_offset_us.is_none() || self.seen.is_none() || self.flavour.is_none() {
            return;
        }
        let needs_geo = self
            .missions
            .items
            .iter()
            .any(|it| mission::is_global(it.frame));
        if st.mission_from.is_some() && needs_geo && self.geo.is_none() {
            return;
        }
        self.rejoin = None;
        match self.start_at(st) {
            Ok(()) => {
                tracing::info!(sysid = self.sysid, "rejoined the saved formation in phase")
            }
            Err(e) => tracing::warn!(sysid = self.sysid, "cannot rejoin the saved formation: {e}"),
        }
    }
}
