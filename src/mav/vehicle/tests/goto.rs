//! Go to a location: DO_REPOSITION and ArduPilot's guided waypoint, with
//! each autopilot's result codes, flown by a plain tracking controller.

use super::*;

/// Home is [47, 8, 500 m]; a point `n` m north and `e` m east of it.
fn latlon(b: &Bench, n: f64, e: f64) -> (i32, i32) {
    let (la, lo) = b.v.geo.to_global(Vec2::new(n, e));
    ((la * 1e7).round() as i32, (lo * 1e7).round() as i32)
}

impl Bench {
    fn reposition(&mut self, frame: MavFrame, xy: (i32, i32), alt: f32, flags: f32) -> MavResult {
        let ctx = ctx(&self.lib, &self.running, self.sim_us, self.gcs_hb);
        self.v.run_command(
            &ctx,
            GCS,
            Command {
                command: MavCmd::MAV_CMD_DO_REPOSITION,
                p: [-1.0, flags, 0.0, f32::NAN, xy.0 as f32, xy.1 as f32, alt],
                int_xy: Some((frame, xy.0, xy.1)),
            },
        )
    }

    /// DO_REPOSITION with the mode-change flag to a point `n` m north and
    /// `e` m east of home, `amsl` m above sea level.
    fn goto(&mut self, n: f64, e: f64, amsl: f32) -> MavResult {
        let xy = latlon(self, n, e);
        self.reposition(MavFrame::MAV_FRAME_GLOBAL_INT, xy, amsl, 1.0)
    }

    /// Flies `secs` with a PD controller on the slot (what any tracking
    /// agent does); returns the largest slot acceleration seen, m/s².
    fn track(&mut self, secs: f64) -> f64 {
        let dt = self.v.cfg.dt;
        let dt_us = (dt * 1e6) as u64;
        let mut worst: f64 = 0.0;
        for _ in 0..(secs / dt).round() as usize {
            let t = self.sim_us;
            let p = |k: u64| self.v.target.at(t + k * dt_us);
            let (p0, p1, p2) = (p(0), p(1), p(2));
            worst = worst.max(((p2 - p1) - (p1 - p0)).norm() / (dt * dt));
            let u = (p0 - self.v.state.pos) * 1.0 + ((p1 - p0) / dt - self.v.state.vel) * 2.0;
            self.fly(dt, u);
        }
        worst
    }

    /// The slot's speed over the next millisecond, m/s.
    fn slot_speed(&self) -> f64 {
        (self.v.target.at(self.sim_us + 1000) - self.v.target.at(self.sim_us)).norm() / 1e-3
    }

    /// MISSION_ACK results sent since the last call.
    fn mission_acks(&mut self) -> Vec<MavMissionResult> {
        let mut out = vec![];
        while let Some((_, m)) = self.v.poll_transmit() {
            if let MavMessage::MISSION_ACK(a) = m {
                out.push(a.mavtype);
            }
        }
        out
    }

    fn guided_item(&mut self, current: u8, n: f64, e: f64, alt: f32) -> bool {
        let (x, y) = latlon(self, n, e);
        let it = MISSION_ITEM_INT_DATA {
            x,
            y,
            z: alt,
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            current,
            autocontinue: 1,
            ..Default::default()
        };
        let ctx = ctx(&self.lib, &self.running, self.sim_us, self.gcs_hb);
        self.v
            .guided_item(&ctx, GCS, &MavMessage::MISSION_ITEM_INT(it))
    }
}

#[test]
fn a_reposition_is_flown_in_each_autopilots_goto_mode_within_the_acceleration_limit() {
    for (f, mode) in [
        (Flavour::Px4, Mode::Loiter),
        (Flavour::ArduPilot, Mode::Guided),
    ] {
        let mut b = Bench::new(f);
        b.airborne(10.0);
        b.mode(Mode::Stabilize);
        let xy = latlon(&b, 40.0, 30.0);
        // AMSL: home is 500 m, so 512 m is 12 m above it.
        let r = b.reposition(MavFrame::MAV_FRAME_GLOBAL_INT, xy, 512.0, 1.0);
        assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED, "{f:?}");
        assert_eq!(b.v.mode, mode, "{f:?}");
        let worst = b.track(60.0);
        let miss = (b.v.state.pos - Vec2::new(40.0, 30.0)).norm();
        assert!(miss < 0.2, "{f:?}: {miss} m from the destination");
        assert!((b.v.alt - 12.0).abs() < 0.1, "{f:?}: alt {}", b.v.alt);
        assert!(b.v.state.vel.norm() < 0.05, "{f:?}: still moving");
        let limit = b.v.params.value(P::MPC_ACC_HOR);
        assert!(worst <= limit * 1.05, "{f:?}: slot accel {worst} > {limit}");
        // A relative-altitude frame, and NaN lat/lon: only the height
        // moves. Without the mode flag PX4's commander answers
        // UNSUPPORTED, and its navigator flies it in Hold all the same.
        let keep = (i32::MAX, i32::MAX);
        let r = b.reposition(MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, keep, 20.0, 0.0);
        let want = match f {
            Flavour::Px4 => MavResult::MAV_RESULT_UNSUPPORTED,
            Flavour::ArduPilot => MavResult::MAV_RESULT_ACCEPTED,
        };
        assert_eq!(r, want, "{f:?}");
        b.track(20.0);
        assert!(
            (b.v.state.pos - Vec2::new(40.0, 30.0)).norm() < 0.2,
            "{f:?}"
        );
        assert!((b.v.alt - 20.0).abs() < 0.1, "{f:?}: alt {}", b.v.alt);
    }
}

#[test]
fn a_reposition_given_in_flight_starts_from_the_stopping_point() {
    let mut b = Bench::new(Flavour::ArduPilot);
    b.airborne(10.0);
    let r = b.goto(0.0, 60.0, 510.0);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    b.track(20.0);
    assert!(b.v.state.vel.y > 2.0, "cruising east: {}", b.v.state.vel);
    // Turned back mid-leg: the new path begins ahead, where it can stop.
    let here = b.v.state.pos;
    let r = b.goto(0.0, 0.0, 510.0);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert!(b.v.target.at(b.sim_us).y > here.y + 1.0);
    b.track(60.0);
    assert!(b.v.state.pos.norm() < 0.2, "{}", b.v.state.pos);
    // All NaN (QGroundControl's pause on PX4): stop where it can.
    let r = b.goto(0.0, 60.0, 510.0);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    b.track(20.0);
    let (pos, vel) = (b.v.state.pos, b.v.state.vel);
    assert!(vel.y > 2.0);
    let keep = (i32::MAX, i32::MAX);
    let r = b.reposition(MavFrame::MAV_FRAME_GLOBAL_INT, keep, f32::NAN, 1.0);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    b.track(30.0);
    let stop = pos.y + vel.y * vel.y / (2.0 * b.v.params.value(P::MPC_ACC_HOR));
    assert!(b.v.state.vel.norm() < 0.05);
    assert!(
        (b.v.state.pos.y - stop).abs() < 0.5,
        "stopped at {} not {stop}",
        b.v.state.pos.y
    );
}

#[test]
fn a_speed_change_applies_to_the_goto_under_way() {
    let mut b = Bench::new(Flavour::ArduPilot);
    b.airborne(10.0);
    let r = b.goto(200.0, 0.0, 510.0);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    b.track(15.0);
    let cruise = b.v.params.value(P::MPC_XY_CRUISE);
    assert!(
        (b.v.state.vel.x - cruise).abs() < 0.05,
        "cruising at {}",
        b.v.state.vel.x
    );
    // The change is blended: the slot slows from the cruise speed to the
    // new one at MPC_ACC_HOR, never easing off to a stop in between, and
    // speeds up again from 1.5 m/s to 3 without slowing first.
    for (speed, secs) in [(1.5f32, 15.0), (3.0, 10.0)] {
        let r = b.cmd(
            MavCmd::MAV_CMD_DO_CHANGE_SPEED,
            [1., speed, -1., 0., 0., 0., 0.],
        );
        assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
        let acc = b.v.params.value(P::MPC_ACC_HOR);
        let (mut slowest, mut worst) = (f64::INFINITY, 0.0f64);
        for _ in 0..(secs * 10.0) as usize {
            worst = worst.max(b.track(0.1));
            slowest = slowest.min(b.slot_speed());
        }
        assert!(slowest > 1.5 - 1e-6, "the slot dropped to {slowest} m/s");
        assert!(worst <= acc + 1e-6, "the slot asked {worst} m/s^2");
        assert!(
            (b.v.state.vel.x - f64::from(speed)).abs() < 0.05,
            "now at {}",
            b.v.state.vel.x
        );
    }
    b.track(120.0);
    assert!((b.v.state.pos - Vec2::new(200.0, 0.0)).norm() < 0.2);
    // MPC_XY_VEL_MAX (MAVSDK's set_maximum_speed) caps any speed asked.
    b.v.params.set("MPC_XY_VEL_MAX", 2.0).unwrap();
    let r = b.cmd(
        MavCmd::MAV_CMD_DO_CHANGE_SPEED,
        [1., 8., -1., 0., 0., 0., 0.],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(b.goto(0.0, 0.0, 510.0), MavResult::MAV_RESULT_ACCEPTED);
    b.track(30.0);
    assert!(
        (b.v.state.vel.x + 2.0).abs() < 0.05,
        "capped at {}",
        b.v.state.vel.x
    );
}

#[test]
fn a_reposition_that_cannot_be_flown_is_refused_with_each_autopilots_code() {
    use MavResult::*;
    for f in [Flavour::Px4, Flavour::ArduPilot] {
        let px4 = f == Flavour::Px4;
        let mut b = Bench::new(f);
        let xy = latlon(&b, 10.0, 0.0);
        // On the ground: ArduPilot refuses; PX4's commander switches to
        // Hold (always allowed disarmed) and its navigator, not armed,
        // drops the position.
        let want = if px4 {
            MAV_RESULT_ACCEPTED
        } else {
            MAV_RESULT_FAILED
        };
        assert_eq!(
            b.reposition(MavFrame::MAV_FRAME_GLOBAL_INT, xy, 510.0, 1.0),
            want
        );
        if px4 {
            assert_eq!(b.v.mode, Mode::Loiter);
            // A flag PX4 does not know: UNSUPPORTED, and nothing kept.
            let r = b.reposition(MavFrame::MAV_FRAME_GLOBAL_INT, xy, 510.0, 3.0);
            assert_eq!(r, MAV_RESULT_UNSUPPORTED);
            assert!(b.v.pending_goto.is_none());
        }
        b.airborne(10.0);
        let before = b.v.target.at(b.sim_us);
        assert!(before.norm() < 0.2, "{f:?}: the ground's reposition flown");
        // A frame that is not global, and a latitude off the globe.
        let r = b.reposition(MavFrame::MAV_FRAME_LOCAL_NED, xy, 510.0, 1.0);
        assert_eq!(r, MAV_RESULT_DENIED, "{f:?}");
        let r = b.reposition(MavFrame::MAV_FRAME_GLOBAL_INT, (950_000_000, 0), 510.0, 1.0);
        assert_eq!(r, MAV_RESULT_DENIED, "{f:?}");
        assert_eq!(b.v.target.at(b.sim_us), before, "{f:?}: target moved");
        // Outside the fence: ArduPilot refuses, PX4 holds and says so.
        b.v.params.set_internal(P::FENCE_ENABLE, 1.0);
        b.v.params.set_internal(P::FENCE_RADIUS, 50.0);
        b.texts();
        let far = latlon(&b, 80.0, 0.0);
        let r = b.reposition(MavFrame::MAV_FRAME_GLOBAL_INT, far, 510.0, 1.0);
        assert_eq!(
            r,
            if px4 {
                MAV_RESULT_ACCEPTED
            } else {
                MAV_RESULT_FAILED
            }
        );
        assert!(
            b.texts().iter().any(|t| t.contains("outside geofence")),
            "{f:?}"
        );
        b.track(10.0);
        assert!(
            b.v.state.pos.norm() < 0.2,
            "{f:?}: flew toward the fenced point"
        );
        assert_eq!(b.v.mode, if px4 { Mode::Loiter } else { Mode::Guided });
    }
    // ArduPilot outside GUIDED without the mode-change flag.
    let mut b = Bench::new(Flavour::ArduPilot);
    b.airborne(10.0);
    b.mode(Mode::Loiter);
    let xy = latlon(&b, 10.0, 0.0);
    assert_eq!(
        b.reposition(MavFrame::MAV_FRAME_GLOBAL_INT, xy, 510.0, 0.0),
        MAV_RESULT_DENIED
    );
    assert_eq!(b.v.mode, Mode::Loiter);
}

#[test]
fn px4_answers_a_reposition_without_the_mode_flag_unsupported_and_its_navigator_takes_it() {
    use MavResult::*;
    let mut b = Bench::new(Flavour::Px4);
    b.airborne(10.0);
    // Position mode (the take-off ends in Hold).
    assert_eq!(b.mode(Mode::Guided), MAV_RESULT_ACCEPTED);
    let xy = latlon(&b, -20.0, 10.0);
    let r = b.reposition(MavFrame::MAV_FRAME_GLOBAL_INT, xy, 510.0, 0.0);
    assert_eq!(r, MAV_RESULT_UNSUPPORTED);
    assert_eq!(b.v.mode, Mode::Guided);
    b.track(10.0);
    assert!(b.v.state.pos.norm() < 0.2, "flew before Hold");
    assert_eq!(b.mode(Mode::Loiter), MAV_RESULT_ACCEPTED);
    b.track(40.0);
    assert!((b.v.state.pos - Vec2::new(-20.0, 10.0)).norm() < 0.2);
    // In Hold a flag PX4 does not know is UNSUPPORTED too, and flown.
    let xy = latlon(&b, 0.0, 0.0);
    let r = b.reposition(MavFrame::MAV_FRAME_GLOBAL_INT, xy, 510.0, 3.0);
    assert_eq!(r, MAV_RESULT_UNSUPPORTED);
    b.track(40.0);
    assert!(b.v.state.pos.norm() < 0.2, "at {:?}", b.v.state.pos);
    assert_eq!(b.v.mode, Mode::Loiter);
}

#[test]
fn ardupilot_flies_a_guided_waypoint_only_in_guided() {
    use MavMissionResult::*;
    let mut b = Bench::new(Flavour::ArduPilot);
    b.airborne(10.0);
    b.mode(Mode::Loiter);
    assert!(b.guided_item(2, 30.0, -10.0, 15.0));
    assert_eq!(b.mission_acks(), vec![MAV_MISSION_ERROR]);
    b.mode(Mode::Guided);
    assert!(b.guided_item(2, 30.0, -10.0, 15.0));
    assert_eq!(b.mission_acks(), vec![MAV_MISSION_ACCEPTED]);
    b.track(40.0);
    assert!((b.v.state.pos - Vec2::new(30.0, -10.0)).norm() < 0.2);
    assert!((b.v.alt - 15.0).abs() < 0.1);
    // current = 3: the height alone.
    assert!(b.guided_item(3, 0.0, 0.0, 8.0));
    assert_eq!(b.mission_acks(), vec![MAV_MISSION_ACCEPTED]);
    b.track(10.0);
    assert!((b.v.state.pos - Vec2::new(30.0, -10.0)).norm() < 0.2);
    assert!((b.v.alt - 8.0).abs() < 0.1);
    // Neither touches the stored mission.
    assert!(b.v.missions.items.is_empty());
    // PX4 has no guided item: it is the mission protocol's to answer.
    let mut b = Bench::new(Flavour::Px4);
    b.airborne(10.0);
    assert!(!b.guided_item(2, 30.0, -10.0, 15.0));
}

#[test]
fn px4_changes_altitude_where_it_can_stop_and_ardupilot_does_not_know_the_command() {
    for f in [Flavour::Px4, Flavour::ArduPilot] {
        let mut b = Bench::new(f);
        let amsl = b.v.cfg.home[2] as f32;
        let change = [amsl + 20.0, 0., 0., 0., 0., 0., 0.];
        if f == Flavour::Px4 {
            // On the ground: Hold, as for a reposition, and nothing flown.
            let r = b.cmd(MavCmd::MAV_CMD_DO_CHANGE_ALTITUDE, change);
            assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
            assert_eq!(b.v.mode, Mode::Loiter);
            assert!(b.v.pending_goto.is_none());
        }
        b.airborne(10.0);
        assert_eq!(
            b.goto(100.0, 0.0, amsl + 10.0),
            MavResult::MAV_RESULT_ACCEPTED
        );
        b.track(10.0);
        let r = b.cmd(MavCmd::MAV_CMD_DO_CHANGE_ALTITUDE, change);
        if f == Flavour::ArduPilot {
            assert_eq!(r, MavResult::MAV_RESULT_UNSUPPORTED);
            b.track(120.0);
            assert!((b.v.state.pos - Vec2::new(100.0, 0.0)).norm() < 0.2);
            assert!((b.v.alt - 10.0).abs() < 0.1, "alt {}", b.v.alt);
            continue;
        }
        assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
        assert_eq!(b.v.mode, Mode::Loiter);
        let v = b.v.state.vel;
        let stop = b.v.state.pos + v * (v.norm() / (2.0 * b.v.params.value(P::MPC_ACC_HOR)));
        b.track(60.0);
        assert!(
            (b.v.state.pos - stop).norm() < 0.5,
            "held at {:?}, not {stop:?}",
            b.v.state.pos
        );
        assert!((b.v.alt - 20.0).abs() < 0.1, "alt {}", b.v.alt);
    }
}
