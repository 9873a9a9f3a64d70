//! The parameter table of one vehicle: list, read, set (sans-IO).
//!
//! Values live for the run; the service keeps them across restarts with
//! `--state DIR`.
//! Integer parameters go on the wire the way the flavour's autopilot
//! encodes them: ArduPilot casts to float, PX4 copies the bytes; which one
//! is advertised in AUTOPILOT_VERSION capabilities.

use ::mavlink::dialects::common::*;

use super::time::Peer;

/// A reply and where it goes (None = every ground station).
pub type Reply = (Option<Peer>, MavMessage);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    /// `value as f32` (ArduPilot, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST).
    CCast,
    /// The integer's bytes reinterpreted as f32 (PX4, ..._PARAM_ENCODE_BYTEWISE).
    Bytewise,
}

/// Typed handles of the parameters every vehicle has: a misspelt name is a
/// compile error instead of a NaN that silently turns comparisons false.
macro_rules! param_ids {
    ($($n:ident),* $(,)?) => {
        #[allow(non_camel_case_types)]
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub enum P {
            $($n),*
        }
        impl P {
            pub const ALL: &'static [P] = &[$(P::$n),*];
            /// The MAVLink name.
            pub fn name(self) -> &'static str {
                match self {
                    $(P::$n => stringify!($n)),*
                }
            }
        }
    };
}

param_ids!(
    SYSID_THISMAV,
    FORM_ID,
    FORM_SLOT,
    FORM_N,
    FORM_ORIG_N,
    FORM_ORIG_E,
    FORM_ASSEMBLE,
    FORM_CENTRE,
    WPNAV_SPEED,
    MPC_XY_CRUISE,
    WPNAV_ACCEL,
    MPC_ACC_HOR,
    WPNAV_RADIUS,
    NAV_ACC_RAD,
    PILOT_TKOFF_ALT,
    MIS_TAKEOFF_ALT,
    WPNAV_SPEED_UP,
    WPNAV_SPEED_DN,
    RTL_ALT,
    RTL_RETURN_ALT,
    MPC_XY_VEL_MAX,
    COM_OF_LOSS_T,
    GUID_TIMEOUT,
    COM_RC_IN_MODE,
    FS_GCS_ENABLE,
    FS_GCS_TIMEOUT,
    FENCE_ENABLE,
    FENCE_RADIUS,
    FENCE_ALT_MAX,
    FENCE_ACTION,
);

#[derive(Debug, Clone)]
pub struct Param {
    pub name: &'static str,
    pub kind: MavParamType,
    pub value: f64,
    pub min: f64,
    pub max: f64,
    pub read_only: bool,
    pub doc: &'static str,
    /// The value the vehicle started with (param.pck's defaults).
    pub default: f64,
}

/// Why a PARAM_SET was not applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SetError {
    Unknown,
    NotFinite,
    OutOfRange,
    ReadOnly,
}

#[derive(Debug, Clone)]
pub struct Params {
    table: Vec<Param>,
    /// Table index of each typed handle (`P as usize`), found once.
    slots: Vec<Option<usize>>,
    pub encoding: Encoding,
}

fn p(id: P, kind: MavParamType, value: f64, min: f64, max: f64, doc: &'static str) -> Param {
    Param {
        name: id.name(),
        kind,
        value,
        min,
        max,
        read_only: false,
        doc,
        default: value,
    }
}

/// Names of the parameters every vehicle has, with their meaning, for the
/// README table (`swarmgate sitl --list-params`).
/// Where the configuration seats a vehicle in its group's formation: the
/// start values of FORM_SLOT, FORM_N and FORM_ORIG_N/E.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Seat {
    pub slot: usize,
    /// Vehicles the formation is flown with (0: the formation's own count).
    pub count: usize,
    /// Formation origin, north and east of home, m.
    pub origin: [f64; 2],
}

pub fn defaults(sysid: u8, seat: &Seat, takeoff_alt: f64, speed: f64) -> Vec<Param> {
    let slot = seat.slot;
    use MavParamType::*;
    let i32t = MAV_PARAM_TYPE_INT32;
    let f = MAV_PARAM_TYPE_REAL32;
    let mut v = vec![
        Param {
            read_only: true,
            ..p(P::SYSID_THISMAV, i32t, sysid as f64, 1.0, 254.0, "this vehicle's MAVLink system id (read-only)")
        },
        p(P::FORM_ID, i32t, -1.0, -1.0, 1000.0, "library formation flown in the formation mode: index in `swarmgate formations list` order (-1 = the configured one)"),
        p(P::FORM_SLOT, i32t, slot as f64, 0.0, 253.0, "this vehicle's slot in the formation"),
        p(P::FORM_N, i32t, seat.count as f64, 0.0, 254.0, "vehicles the formation is flown with, for formations that scale (0 = the formation's own count); the vehicles of one group share it"),
        p(P::FORM_ORIG_N, f, seat.origin[0], -1e5, 1e5, "formation origin north of home, m"),
        p(P::FORM_ORIG_E, f, seat.origin[1], -1e5, 1e5, "formation origin east of home, m"),
        p(P::FORM_ASSEMBLE, f, 10.0, 0.0, 600.0, "after MISSION_START, slots wait this long at their first waypoint before moving, s (the same for every vehicle, so they still set off together)"),
        p(P::FORM_CENTRE, i32t, 0.0, 0.0, 1.0, "1: the uploaded mission is the formation centre's path, flown with the FORM_ID shape"),
        p(P::WPNAV_SPEED, f, speed * 100.0, 10.0, 2000.0, "mission speed, cm/s (ArduPilot name; DO_CHANGE_SPEED overrides)"),
        p(P::MPC_XY_CRUISE, f, speed, 0.1, 20.0, "mission speed, m/s (PX4 name; kept equal to WPNAV_SPEED/100)"),
        p(P::WPNAV_ACCEL, f, 100.0, 10.0, 500.0, "most a mission's slot accelerates, brakes or turns, cm/s^2 (ArduPilot name; the vehicle gives 200 along an axis, 141 in every direction)"),
        p(P::MPC_ACC_HOR, f, 1.0, 0.1, 5.0, "most a mission's slot accelerates, brakes or turns, m/s^2 (PX4 name; kept equal to WPNAV_ACCEL/100)"),
        p(P::WPNAV_RADIUS, f, 100.0, 0.0, 1000.0, "a mission's slot rounds each corner within this distance of the waypoint, cm (0: stops at every waypoint; ArduPilot name)"),
        p(P::NAV_ACC_RAD, f, 1.0, 0.0, 10.0, "a mission's slot rounds each corner within this distance of the waypoint, m (PX4 name; kept equal to WPNAV_RADIUS/100)"),
        p(P::PILOT_TKOFF_ALT, f, takeoff_alt * 100.0, 50.0, 10000.0, "take-off altitude when the command gives none, cm (ArduPilot name)"),
        p(P::MIS_TAKEOFF_ALT, f, takeoff_alt, 0.5, 100.0, "take-off altitude when the command gives none, m (PX4 name; kept equal to PILOT_TKOFF_ALT/100)"),
        p(P::WPNAV_SPEED_UP, f, 250.0, 10.0, 1000.0, "climb rate, cm/s"),
        p(P::WPNAV_SPEED_DN, f, 150.0, 10.0, 500.0, "descent rate, cm/s"),
        p(P::RTL_ALT, i32t, 1500.0, 0.0, 30000.0, "return altitude, cm (0 = current; ArduPilot name, an integer as there)"),
        p(P::RTL_RETURN_ALT, f, 15.0, 0.0, 300.0, "return altitude, m (PX4 name, what MAVSDK's set_return_to_launch_altitude writes; kept equal to RTL_ALT/100)"),
        p(P::MPC_XY_VEL_MAX, f, 12.0, 0.5, 20.0, "most any mission, go-to or position setpoint flies horizontally, m/s (PX4 name, what MAVSDK's set_maximum_speed writes); caps MPC_XY_CRUISE and DO_CHANGE_SPEED"),
        p(P::COM_OF_LOSS_T, f, 1.0, 0.1, 60.0, "PX4 flavour: seconds without an offboard setpoint before the failsafe (AUTO.LOITER)"),
        p(P::GUID_TIMEOUT, f, 3.0, 0.1, 60.0, "ArduPilot flavour: seconds without a GUIDED setpoint before the vehicle holds position"),
        p(P::COM_RC_IN_MODE, i32t, 4.0, 0.0, 4.0, "RC input mode (PX4 name; 4 = no RC, as MAVSDK expects of a SITL)"),
        p(P::FS_GCS_ENABLE, i32t, 0.0, 0.0, 3.0, "GCS heartbeat-loss failsafe: 0 off, 1 RTL, 2 LAND, 3 hold (LOITER); armed only once a GCS heartbeat was heard"),
        p(P::FS_GCS_TIMEOUT, f, 5.0, 1.0, 120.0, "seconds without a GCS heartbeat before the GCS failsafe"),
        p(P::FENCE_ENABLE, i32t, 0.0, 0.0, 1.0, "geofence: 1 = a circle of FENCE_RADIUS around home and a ceiling of FENCE_ALT_MAX"),
        p(P::FENCE_RADIUS, f, 300.0, 10.0, 10000.0, "geofence circle radius around home, m"),
        p(P::FENCE_ALT_MAX, f, 100.0, 5.0, 1000.0, "geofence ceiling above home, m"),
        p(P::FENCE_ACTION, i32t, 1.0, 0.0, 3.0, "on a fence breach: 0 report only, 1 RTL, 2 LAND, 3 hold (LOITER); reported by STATUSTEXT and SYS_STATUS geofence health"),
    ];
    v.sort_by_key(|p| p.name);
    v
}

impl Params {
    pub fn new(table: Vec<Param>, encoding: Encoding) -> Params {
        let slots = P::ALL
            .iter()
            .map(|id| table.iter().position(|p| p.name == id.name()))
            .collect();
        Params {
            table,
            slots,
            encoding,
        }
    }
    pub fn len(&self) -> usize {
        self.table.len()
    }
    pub fn is_empty(&self) -> bool {
        self.table.is_empty()
    }
    pub fn get(&self, index: usize) -> Option<&Param> {
        self.table.get(index)
    }
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.table.iter().position(|p| p.name == name)
    }
    /// A parameter's value. Every table made by [`defaults`] has every
    /// handle (tested); a table without one reads NaN.
    pub fn value(&self, id: P) -> f64 {
        self.slots[id as usize]
            .map(|i| self.table[i].value)
            .unwrap_or(f64::NAN)
    }
    /// Sets from inside the vehicle (no range check; used to keep twin
    /// parameters in step).
    pub fn set_internal(&mut self, id: P, v: f64) {
        if let Some(i) = self.slots[id as usize] {
            self.table[i].value = v;
        }
    }

    /// The wire value of parameter `i`.
    pub fn wire_value(&self, i: usize) -> f32 {
        let p = &self.table[i];
        if p.kind == MavParamType::MAV_PARAM_TYPE_REAL32 || self.encoding == Encoding::CCast {
            return p.value as f32;
        }
        f32::from_bits((p.value as i32) as u32)
    }

    /// Decodes a wire value for parameter `i`.
    fn decode_wire(&self, i: usize, v: f32) -> f64 {
        let p = &self.table[i];
        if p.kind == MavParamType::MAV_PARAM_TYPE_REAL32 || self.encoding == Encoding::CCast {
            return v as f64;
        }
        v.to_bits() as i32 as f64
    }

    /// Applies a PARAM_SET. On success returns the index; the caller
    /// answers with PARAM_VALUE either way (the current value) or
    /// PARAM_ERROR for unknown names.
    pub fn set(&mut self, name: &str, wire: f32) -> Result<usize, (Option<usize>, SetError)> {
        let i = self.index_of(name).ok_or((None, SetError::Unknown))?;
        let v = self.decode_wire(i, wire);
        let p = &self.table[i];
        if !v.is_finite() {
            return Err((Some(i), SetError::NotFinite));
        }
        if p.read_only {
            return Err((Some(i), SetError::ReadOnly));
        }
        if v < p.min || v > p.max {
            return Err((Some(i), SetError::OutOfRange));
        }
        let v = if p.kind == MavParamType::MAV_PARAM_TYPE_INT32 {
            v.round()
        } else {
            v
        };
        self.table[i].value = v;
        // Twin names for the two flavours stay equal.
        match name {
            "WPNAV_SPEED" => self.set_internal(P::MPC_XY_CRUISE, v / 100.0),
            "MPC_XY_CRUISE" => self.set_internal(P::WPNAV_SPEED, v * 100.0),
            "WPNAV_ACCEL" => self.set_internal(P::MPC_ACC_HOR, v / 100.0),
            "MPC_ACC_HOR" => self.set_internal(P::WPNAV_ACCEL, v * 100.0),
            "WPNAV_RADIUS" => self.set_internal(P::NAV_ACC_RAD, v / 100.0),
            "NAV_ACC_RAD" => self.set_internal(P::WPNAV_RADIUS, v * 100.0),
            "PILOT_TKOFF_ALT" => self.set_internal(P::MIS_TAKEOFF_ALT, v / 100.0),
            "MIS_TAKEOFF_ALT" => self.set_internal(P::PILOT_TKOFF_ALT, v * 100.0),
            "RTL_ALT" => self.set_internal(P::RTL_RETURN_ALT, v / 100.0),
            "RTL_RETURN_ALT" => self.set_internal(P::RTL_ALT, (v * 100.0).round()),
            _ => {}
        }
        Ok(i)
    }
}

impl Params {
    /// The parameter microservice: answers PARAM_REQUEST_LIST, _READ and
    /// PARAM_SET addressed to us. None when `msg` is not a parameter
    /// message. Vehicles and the gateway's agent component share it.
    pub fn handle(&mut self, from: Peer, msg: &MavMessage) -> Option<Vec<Reply>> {
        let mut out = vec![];
        match msg {
            MavMessage::PARAM_REQUEST_LIST(_) => {
                for i in 0..self.len() {
                    out.push((Some(from), self.param_value(i)));
                }
            }
            MavMessage::PARAM_REQUEST_READ(r) => {
                let idx = if r.param_index >= 0 {
                    Some(r.param_index as usize).filter(|&i| i < self.len())
                } else {
                    self.index_of(r.param_id.to_str().unwrap_or(""))
                };
                match idx {
                    Some(i) => out.push((Some(from), self.param_value(i))),
                    None => out.push(param_error(
                        from,
                        &r.param_id,
                        r.param_index,
                        MavParamError::MAV_PARAM_ERROR_DOES_NOT_EXIST,
                    )),
                }
            }
            MavMessage::PARAM_SET(s) => {
                let name = s.param_id.to_str().unwrap_or("").to_string();
                match self.set(&name, s.param_value) {
                    // A change is announced to every GCS, as autopilots do.
                    Ok(i) => out.push((None, self.param_value(i))),
                    Err((Some(i), why)) => {
                        out.push((Some(from), self.param_value(i)));
                        let code = match why {
                            SetError::ReadOnly => MavParamError::MAV_PARAM_ERROR_READ_ONLY,
                            _ => MavParamError::MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE,
                        };
                        out.push(param_error(from, &s.param_id, i as i16, code));
                    }
                    Err((None, _)) => out.push(param_error(
                        from,
                        &s.param_id,
                        -1,
                        MavParamError::MAV_PARAM_ERROR_DOES_NOT_EXIST,
                    )),
                }
            }
            _ => return None,
        }
        Some(out)
    }

    /// The parameters as ArduPilot's packed `@PARAM/param.pck`, with or
    /// without the defaults (see [`crate::mav::ftp::param_pck`]); values
    /// as PARAM_VALUE reports them.
    pub fn packed(&self, with_defaults: bool) -> Vec<u8> {
        let list: Vec<crate::mav::ftp::PackedParam<'_>> = self
            .table
            .iter()
            .map(|p| crate::mav::ftp::PackedParam {
                name: p.name,
                kind: match p.kind {
                    MavParamType::MAV_PARAM_TYPE_INT8 | MavParamType::MAV_PARAM_TYPE_UINT8 => 1,
                    MavParamType::MAV_PARAM_TYPE_INT16 | MavParamType::MAV_PARAM_TYPE_UINT16 => 2,
                    MavParamType::MAV_PARAM_TYPE_INT32 | MavParamType::MAV_PARAM_TYPE_UINT32 => 3,
                    _ => 4,
                },
                value: p.value,
                default: p.default,
            })
            .collect();
        crate::mav::ftp::param_pck(&list, with_defaults)
    }

    /// The settable values, for a state file.
    pub fn saved(&self) -> Vec<(String, f64)> {
        self.table
            .iter()
            .filter(|p| !p.read_only)
            .map(|p| (p.name.to_string(), p.value))
            .collect()
    }

    /// Values from a state file, each checked as a PARAM_SET would be; the
    /// error names the parameter. Nothing is changed unless all are good.
    pub fn restore(&mut self, values: &[(String, f64)]) -> Result<(), String> {
        let mut next = self.table.clone();
        for (name, v) in values {
            let p = next
                .iter_mut()
                .find(|p| p.name == name)
                .ok_or(format!("unknown parameter {name}"))?;
            if p.read_only {
                return Err(format!("{name} is read-only"));
            }
            if !v.is_finite() || *v < p.min || *v > p.max {
                return Err(format!("{name} = {v} is outside {}..{}", p.min, p.max));
            }
            p.value = *v;
        }
        self.table = next;
        Ok(())
    }

    fn param_value(&self, i: usize) -> MavMessage {
        let p = self.get(i).expect("index in range");
        MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: self.wire_value(i),
            param_count: self.len() as u16,
            param_index: i as u16,
            param_id: p.name.into(),
            param_type: p.kind,
        })
    }
}

fn param_error(
    to: Peer,
    id: &::mavlink::types::CharArray<16>,
    index: i16,
    e: MavParamError,
) -> Reply {
    (
        Some(to),
        MavMessage::PARAM_ERROR(PARAM_ERROR_DATA {
            param_index: index,
            target_system: to.sysid,
            target_component: to.compid,
            param_id: *id,
            error: e,
        }),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_typed_handle_is_in_the_table_exactly_once() {
        let table = Params::new(
            defaults(
                3,
                &Seat {
                    slot: 2,
                    ..Seat::default()
                },
                5.0,
                4.0,
            ),
            Encoding::CCast,
        );
        assert_eq!(P::ALL.len(), table.len(), "a parameter without a handle");
        for &id in P::ALL {
            assert!(!table.value(id).is_nan(), "{} missing", id.name());
            assert_eq!(
                table.get(table.index_of(id.name()).unwrap()).unwrap().name,
                id.name()
            );
        }
        assert_eq!(table.value(P::SYSID_THISMAV), 3.0);
        assert_eq!(table.value(P::FORM_SLOT), 2.0);
    }

    fn params(e: Encoding) -> Params {
        Params::new(
            defaults(
                3,
                &Seat {
                    slot: 2,
                    ..Seat::default()
                },
                10.0,
                3.0,
            ),
            e,
        )
    }

    #[test]
    fn set_read_and_refusals() {
        let mut p = params(Encoding::CCast);
        assert_eq!(
            p.set("MPC_XY_CRUISE", 6.5),
            Ok(p.index_of("MPC_XY_CRUISE").unwrap())
        );
        assert_eq!(p.value(P::WPNAV_SPEED), 650.0);
        // MAVSDK writes PX4's return altitude in m; ArduPilot's is in cm.
        p.set("RTL_RETURN_ALT", 25.0).unwrap();
        assert_eq!(p.value(P::RTL_ALT), 2500.0);
        p.set("RTL_ALT", 1200.0).unwrap();
        assert_eq!(p.value(P::RTL_RETURN_ALT), 12.0);
        assert_eq!(p.set("NO_SUCH", 1.0), Err((None, SetError::Unknown)));
        let i = p.index_of("FORM_ORIG_N").unwrap();
        assert_eq!(
            p.set("FORM_ORIG_N", f32::NAN),
            Err((Some(i), SetError::NotFinite))
        );
        assert_eq!(
            p.set("FORM_ORIG_N", f32::INFINITY),
            Err((Some(i), SetError::NotFinite))
        );
        assert_eq!(p.value(P::FORM_ORIG_N), 0.0);
        let s = p.index_of("SYSID_THISMAV").unwrap();
        assert_eq!(
            p.set("SYSID_THISMAV", 9.0),
            Err((Some(s), SetError::ReadOnly))
        );
        assert_eq!(p.value(P::SYSID_THISMAV), 3.0);
        assert!(p.set("FORM_SLOT", 1e9).is_err());
    }

    #[test]
    fn restore_is_checked_and_all_or_nothing() {
        let mut p = params(Encoding::CCast);
        let mut saved = p.saved();
        assert!(saved.iter().all(|(n, _)| n != "SYSID_THISMAV"));
        for (n, v) in saved.iter_mut() {
            if n == "FORM_ORIG_N" {
                *v = 7.0;
            }
        }
        let mut q = params(Encoding::CCast);
        q.restore(&saved).unwrap();
        assert_eq!(q.value(P::FORM_ORIG_N), 7.0);
        // One bad value: nothing changes.
        let bad = vec![
            ("FORM_ORIG_E".to_string(), 3.0),
            ("FORM_SLOT".to_string(), 1e9),
        ];
        assert!(p.restore(&bad).unwrap_err().contains("FORM_SLOT"));
        assert_eq!(p.value(P::FORM_ORIG_E), 0.0);
        assert!(p
            .restore(&[("NOPE".into(), 1.0)])
            .unwrap_err()
            .contains("NOPE"));
        assert!(p.restore(&[("FORM_ORIG_N".into(), f64::NAN)]).is_err());
    }

    #[test]
    fn integer_encodings() {
        let mut px4 = params(Encoding::Bytewise);
        let i = px4.index_of("FORM_SLOT").unwrap();
        assert_eq!(px4.wire_value(i).to_bits(), 2);
        px4.set("FORM_SLOT", f32::from_bits(4)).unwrap();
        assert_eq!(px4.value(P::FORM_SLOT), 4.0);
        let mut ap = params(Encoding::CCast);
        assert_eq!(ap.wire_value(i), 2.0);
        ap.set("FORM_SLOT", 4.0).unwrap();
        assert_eq!(ap.value(P::FORM_SLOT), 4.0);
    }
}
