//! The messages a vehicle streams or sends on request.

use super::*;

/// What the simulated receiver reports: a fix as good as a clear sky gives
/// (horizontal and vertical dilution 0.8 and 1.2, in hundredths).
const GPS_HDOP_CENTI: u16 = 80;
const GPS_VDOP_CENTI: u16 = 120;
const GPS_SATELLITES: u8 = 12;
/// Throttle in the air, percent: a multicopter hovers near half.
const HOVER_THROTTLE: u16 = 50;

impl Vehicle {
    /// The message `id` as this vehicle would send it now, if it can.
    pub fn message(&self, id: u32, sim_us: u64) -> Option<MavMessage> {
        let ms = (sim_us / 1000) as u32;
        let (lat, lon) = self.geo.to_global(self.state.pos);
        let v = self.state.vel;
        Some(match id {
            0 => self.heartbeat(),
            1 => self.sys_status(),
            2 => MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
                time_unix_usec: if self.cfg.boot_unix_us > 0 {
                    self.cfg.boot_unix_us + sim_us
                } else {
                    0
                },
                time_boot_ms: ms,
            }),
            30 => MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: ms,
                roll: (self.accel.y / 9.81).atan() as f32,
                pitch: (-self.accel.x / 9.81).atan() as f32,
                yaw: self.yaw as f32,
                ..Default::default()
            }),
            32 => MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: ms,
                x: self.state.pos.x as f32,
                y: self.state.pos.y as f32,
                z: -self.alt as f32,
                vx: v.x as f32,
                vy: v.y as f32,
                vz: -self.climb as f32,
            }),
            33 => {
                let hdg = (self.heading_deg() * 100.0) as u16;
                MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: ms,
                    lat: (lat * 1e7).round() as i32,
                    lon: (lon * 1e7).round() as i32,
                    alt: ((self.cfg.home[2] + self.alt) * 1000.0).round() as i32,
                    relative_alt: (self.alt * 1000.0).round() as i32,
                    vx: (v.x * 100.0).round() as i16,
                    vy: (v.y * 100.0).round() as i16,
                    vz: (-self.climb * 100.0).round() as i16,
                    hdg,
                })
            }
            24 => self.gps_raw_int(sim_us),
            42 => self.mission_current(),
            74 => self.vfr_hud(),
            85 => {
                let slot = self.target.at(sim_us);
                MavMessage::POSITION_TARGET_LOCAL_NED(POSITION_TARGET_LOCAL_NED_DATA {
                    time_boot_ms: ms,
                    x: slot.x as f32,
                    y: slot.y as f32,
                    z: -self.alt_target as f32,
                    afx: self.accel.x as f32,
                    afy: self.accel.y as f32,
                    // Position and acceleration are meaningful; velocity and yaw are not set.
                    type_mask: PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE
                        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VY_IGNORE
                        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VZ_IGNORE
                        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AZ_IGNORE
                        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE
                        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE,
                    coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
                    ..Default::default()
                })
            }
            148 => self.autopilot_version(),
            242 => self.home_position(),
            // MAVLink 2 spoken and understood (QGroundControl asks a PX4
            // vehicle, and falls back to MAVLink 1 without an answer).
            300 => MavMessage::PROTOCOL_VERSION(PROTOCOL_VERSION_DATA {
                version: 200,
                min_version: 100,
                max_version: 200,
                spec_version_hash: [0; 8],
                library_version_hash: [0; 8],
            }),
            435 => self.available_mode(1)?,
            436 => self.current_mode(),
            245 => MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                landed_state: if !self.in_air() {
                    MavLandedState::MAV_LANDED_STATE_ON_GROUND
                } else if self.climb > 0.1 && self.alt < self.alt_target - 0.5 {
                    MavLandedState::MAV_LANDED_STATE_TAKEOFF
                } else if self.mode == Mode::Land {
                    MavLandedState::MAV_LANDED_STATE_LANDING
                } else {
                    MavLandedState::MAV_LANDED_STATE_IN_AIR
                },
            }),
            _ => return None,
        })
    }

    /// What a script waits on before arming (pymavlink's `wait_gps_fix`
    /// reads VFR_HUD, then a 3D fix with a position and height): the
    /// simulated receiver always has one, and reports where the vehicle is.
    fn gps_raw_int(&self, sim_us: u64) -> MavMessage {
        let (lat, lon) = self.geo.to_global(self.state.pos);
        MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
            time_usec: sim_us,
            lat: (lat * 1e7).round() as i32,
            lon: (lon * 1e7).round() as i32,
            alt: ((self.cfg.home[2] + self.alt) * 1000.0).round() as i32,
            eph: GPS_HDOP_CENTI,
            epv: GPS_VDOP_CENTI,
            vel: (self.state.vel.norm() * 100.0).round() as u16,
            cog: self.course().map_or(u16::MAX, |c| {
                ((c.to_degrees() + 360.0) % 360.0 * 100.0) as u16
            }),
            fix_type: GpsFixType::GPS_FIX_TYPE_3D_FIX,
            satellites_visible: GPS_SATELLITES,
            ..Default::default()
        })
    }

    fn vfr_hud(&self) -> MavMessage {
        let speed = self.state.vel.norm() as f32;
        MavMessage::VFR_HUD(VFR_HUD_DATA {
            // No wind: the air moves with the ground.
            airspeed: speed,
            groundspeed: speed,
            alt: (self.cfg.home[2] + self.alt) as f32,
            climb: self.climb as f32,
            heading: self.heading_deg() as i16,
            throttle: if self.in_air() { HOVER_THROTTLE } else { 0 },
        })
    }

    /// ArduPilot's legacy stream groups (REQUEST_DATA_STREAM, what
    /// MAVProxy sends every vehicle on connecting, `set streamrate`): each
    /// group's messages that a vehicle here streams, as ArduCopter's
    /// `STREAM_*_msgs` lists hold them, go to the rate asked (0 stops
    /// them); MAV_DATA_STREAM_ALL sets every group. The heartbeat is in no
    /// group. PX4 reads the stream id as a message id, which is not
    /// modelled: the PX4 flavour ignores the message.
    pub(super) fn on_request_data_stream(&mut self, ctx: &Ctx<'_>, r: &REQUEST_DATA_STREAM_DATA) {
        use MavDataStream::*;
        if self.cfg.flavour != Flavour::ArduPilot {
            return;
        }
        let hz = match r.start_stop {
            0 => 0.0,
            1 => f64::from(r.req_message_rate),
            _ => return,
        };
        let groups: &[(MavDataStream, &[u32])] = &[
            // SYS_STATUS, MISSION_CURRENT, GPS_RAW_INT.
            (MAV_DATA_STREAM_EXTENDED_STATUS, &[1, 42, 24]),
            // GLOBAL_POSITION_INT, LOCAL_POSITION_NED.
            (MAV_DATA_STREAM_POSITION, &[33, 32]),
            (MAV_DATA_STREAM_EXTRA1, &[30]),
            (MAV_DATA_STREAM_EXTRA2, &[74]),
            (MAV_DATA_STREAM_EXTRA3, &[2]),
        ];
        let all = r.req_stream_id == MAV_DATA_STREAM_ALL;
        for (g, ids) in groups {
            if all || r.req_stream_id == *g {
                for &id in *ids {
                    self.set_stream_hz(id, hz, ctx.link_us);
                }
            }
        }
    }

    /// Streams message `id` at `hz`, or stops it (0).
    fn set_stream_hz(&mut self, id: u32, hz: f64, now_us: u64) {
        if hz > 0.0 {
            self.stream_every(id, (1e6 / hz) as u64, now_us);
        } else {
            self.streams.remove(id);
        }
    }

    /// Streams message `id` every `interval_us`, the first now.
    pub(super) fn stream_every(&mut self, id: u32, interval_us: u64, now_us: u64) {
        self.streams.insert(
            id,
            Stream {
                // At most 50 Hz per stream: the link is shared by the swarm.
                interval_us: interval_us.max(20_000),
                next_us: now_us,
            },
        );
    }

    pub fn heartbeat(&self) -> MavMessage {
        let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED;
        if self.armed {
            base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        if matches!(
            self.mode,
            Mode::Auto | Mode::Rtl | Mode::Land | Mode::Formation
        ) {
            base |= MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED;
        }
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: self.cfg.flavour.encode_mode(self.mode),
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: self.cfg.flavour.autopilot(),
            base_mode: base,
            system_status: if self.armed {
                MavState::MAV_STATE_ACTIVE
            } else {
                MavState::MAV_STATE_STANDBY
            },
            mavlink_version: 3,
        })
    }

    /// The direction of travel, radians east of north, while the vehicle
    /// moves faster than 0.2 m/s (below that it is noise).
    pub(super) fn course(&self) -> Option<f64> {
        let v = self.state.vel;
        (v.norm() > 0.2).then(|| v.y.atan2(v.x))
    }

    /// The heading in degrees, 0 to under 360.
    fn heading_deg(&self) -> f64 {
        let d = self.yaw.to_degrees().rem_euclid(360.0);
        if d >= 360.0 {
            0.0
        } else {
            d
        }
    }

    pub(super) fn sys_status(&self) -> MavMessage {
        use MavSysStatusSensor as S;
        let sensors = S::MAV_SYS_STATUS_SENSOR_3D_GYRO
            | S::MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | S::MAV_SYS_STATUS_SENSOR_3D_MAG
            | S::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | S::MAV_SYS_STATUS_SENSOR_GPS
            | S::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | S::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | S::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | S::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | S::MAV_SYS_STATUS_AHRS
            | S::MAV_SYS_STATUS_PREARM_CHECK
            | S::MAV_SYS_STATUS_GEOFENCE;
        // The geofence is present always, enabled with FENCE_ENABLE, and
        // healthy unless breached (MAVProxy reports a breach when it is
        // not healthy, so it stays healthy while disabled).
        let mut enabled = sensors;
        if self.params.value(P::FENCE_ENABLE) < 1.0 {
            enabled.remove(S::MAV_SYS_STATUS_GEOFENCE);
        }
        let mut health = sensors;
        if self.fence_breach.is_some() {
            health.remove(S::MAV_SYS_STATUS_GEOFENCE);
        }
        MavMessage::SYS_STATUS(SYS_STATUS_DATA {
            onboard_control_sensors_present: sensors,
            onboard_control_sensors_enabled: enabled,
            onboard_control_sensors_health: health,
            load: 100,
            voltage_battery: 12_600,
            current_battery: -1,
            battery_remaining: -1,
            ..Default::default()
        })
    }

    /// AVAILABLE_MODES entry `index` (1-based) of the flavour's modes.
    pub(super) fn available_mode(&self, index: usize) -> Option<MavMessage> {
        let modes = self.cfg.flavour.available_modes();
        let &(m, standard, name) = modes.get(index.checked_sub(1)?)?;
        let non_standard = standard == MavStandardMode::MAV_STANDARD_MODE_NON_STANDARD;
        Some(MavMessage::AVAILABLE_MODES(AVAILABLE_MODES_DATA {
            custom_mode: self.cfg.flavour.encode_mode(m),
            properties: Flavour::mode_properties(m),
            number_modes: modes.len() as u8,
            mode_index: index as u8,
            standard_mode: standard,
            // The name only for modes that are not standard, as the
            // message asks.
            mode_name: if non_standard { name } else { "" }.into(),
        }))
    }

    /// CURRENT_MODE: the mode flown and the one last commanded.
    pub(super) fn current_mode(&self) -> MavMessage {
        MavMessage::CURRENT_MODE(CURRENT_MODE_DATA {
            custom_mode: self.cfg.flavour.encode_mode(self.mode),
            intended_custom_mode: self.cfg.flavour.encode_mode(self.intended_mode),
            standard_mode: self.cfg.flavour.standard_mode(self.mode),
        })
    }

    pub(super) fn mission_current(&self) -> MavMessage {
        let n = self.missions.items.len() as u16;
        let auto = self.mode == Mode::Auto;
        let state = match (n, self.progress) {
            (0, _) => MissionState::MISSION_STATE_NO_MISSION,
            (_, Progress::Complete) => MissionState::MISSION_STATE_COMPLETE,
            (_, Progress::Running { .. }) if auto => MissionState::MISSION_STATE_ACTIVE,
            // PX4 pauses a mission it leaves; ArduPilot stops it.
            (_, Progress::Running { .. }) if self.cfg.flavour == Flavour::Px4 => {
                MissionState::MISSION_STATE_PAUSED
            }
            _ => MissionState::MISSION_STATE_NOT_STARTED,
        };
        // ArduPilot stores home as item 0 and leaves it out of the total.
        let total = match self.cfg.flavour {
            Flavour::ArduPilot => n.saturating_sub(1),
            Flavour::Px4 => n,
        };
        MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
            seq: self.missions.current,
            total,
            mission_state: state,
            mission_mode: u8::from(self.mode == Mode::Auto),
            mission_id: self.missions.plan_id,
            fence_id: 0,
            rally_points_id: 0,
        })
    }

    pub(super) fn home_position(&self) -> MavMessage {
        let (lat, lon) = self.geo.to_global(self.cfg.spawn);
        MavMessage::HOME_POSITION(HOME_POSITION_DATA {
            latitude: (lat * 1e7).round() as i32,
            longitude: (lon * 1e7).round() as i32,
            altitude: (self.cfg.home[2] * 1000.0).round() as i32,
            x: self.cfg.spawn.x as f32,
            y: self.cfg.spawn.y as f32,
            z: 0.0,
            q: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        })
    }

    pub(super) fn autopilot_version(&self) -> MavMessage {
        use MavProtocolCapability as C;
        let mut caps = C::MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | C::MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
            | C::MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | C::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | C::MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | C::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | C::MAV_PROTOCOL_CAPABILITY_FTP
            | C::MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
            | C::MAV_PROTOCOL_CAPABILITY_MISSION_RALLY;
        caps |= match self.params.encoding {
            Encoding::Bytewise => C::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
            Encoding::CCast => C::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST,
        };
        let ver = env!("CARGO_PKG_VERSION")
            .split('.')
            .map(|s| s.parse::<u32>().unwrap_or(0))
            .collect::<Vec<_>>();
        // major.minor.patch, FIRMWARE_VERSION_TYPE_OFFICIAL (255) in the low byte.
        let sw = (ver[0] << 24) | (ver[1] << 16) | (ver[2] << 8) | 255;
        MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
            capabilities: caps,
            uid: 0x5357_4700_0000_0000 | self.sysid as u64,
            flight_sw_version: sw,
            middleware_sw_version: sw,
            ..Default::default()
        })
    }
}
