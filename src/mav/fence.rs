//! Geofences and rally points uploaded through the mission protocol
//! (mission_type FENCE and RALLY): item and plan validation, and the fence
//! as zones in local metres that the vehicle checks itself against.
//!
//! A fence plan is a sequence of items: inclusion or exclusion polygons
//! (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION / _EXCLUSION, param1 the
//! polygon's vertex count, repeated on each of its consecutive vertices),
//! inclusion or exclusion circles (MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION /
//! _EXCLUSION, param1 the radius in metres) and at most one return point
//! (MAV_CMD_NAV_FENCE_RETURN_POINT), all at global coordinates. Rally
//! points are MAV_CMD_NAV_RALLY_POINT items.

use ::mavlink::dialects::common::*;

use crate::core::sim::Vec2;

/// A fence zone in local north/east metres.
#[derive(Debug, Clone, PartialEq)]
pub enum Zone {
    Polygon {
        inclusion: bool,
        vertices: Vec<Vec2>,
    },
    Circle {
        inclusion: bool,
        centre: Vec2,
        radius: f64,
    },
}

impl Zone {
    fn inclusion(&self) -> bool {
        match self {
            Zone::Polygon { inclusion, .. } | Zone::Circle { inclusion, .. } => *inclusion,
        }
    }

    fn contains(&self, p: Vec2) -> bool {
        match self {
            Zone::Circle { centre, radius, .. } => (p - centre).norm() <= *radius,
            Zone::Polygon { vertices, .. } => inside_polygon(p, vertices),
        }
    }
}

/// Even-odd ray casting.
fn inside_polygon(p: Vec2, v: &[Vec2]) -> bool {
    let mut inside = false;
    let mut j = v.len() - 1;
    for i in 0..v.len() {
        let (a, b) = (v[i], v[j]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// How the zones combine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Combine {
    /// ArduPilot: inside every inclusion zone (their intersection).
    Intersection,
    /// PX4: inside at least one inclusion zone.
    Union,
}

/// The uploaded fence, in local metres.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Fence {
    pub zones: Vec<Zone>,
    pub return_point: Option<Vec2>,
}

impl Fence {
    /// Compiles a validated plan; `to_local` maps (lat, lon) degrees to metres.
    pub fn from_items(
        items: &[MISSION_ITEM_INT_DATA],
        to_local: impl Fn(f64, f64) -> Vec2,
    ) -> Fence {
        use MavCmd::*;
        let at = |it: &MISSION_ITEM_INT_DATA| to_local(it.x as f64 * 1e-7, it.y as f64 * 1e-7);
        let mut f = Fence::default();
        let mut i = 0;
        while i < items.len() {
            let it = &items[i];
            match it.command {
                MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
                | MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION => {
                    let n = (it.param1 as usize).max(1);
                    let end = (i + n).min(items.len());
                    f.zones.push(Zone::Polygon {
                        inclusion: it.command == MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                        vertices: items[i..end].iter().map(at).collect(),
                    });
                    i = end;
                    continue;
                }
                MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION | MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION => {
                    f.zones.push(Zone::Circle {
                        inclusion: it.command == MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                        centre: at(it),
                        radius: it.param1 as f64,
                    })
                }
                MAV_CMD_NAV_FENCE_RETURN_POINT => f.return_point = Some(at(it)),
                _ => {}
            }
            i += 1;
        }
        f
    }

    /// Which zone `p` breaks, if any: "exclusion" inside an exclusion zone,
    /// "inclusion" outside the inclusion zones as the flavour combines them.
    pub fn breach(&self, p: Vec2, combine: Combine) -> Option<&'static str> {
        if self.zones.iter().any(|z| !z.inclusion() && z.contains(p)) {
            return Some("exclusion");
        }
        let mut inclusions = self.zones.iter().filter(|z| z.inclusion()).peekable();
        inclusions.peek()?;
        let inside = match combine {
            Combine::Intersection => inclusions.all(|z| z.contains(p)),
            Combine::Union => inclusions.any(|z| z.contains(p)),
        };
        (!inside).then_some("inclusion")
    }
}

fn global_position(it: &MISSION_ITEM_INT_DATA) -> Result<(), MavMissionResult> {
    use MavMissionResult::*;
    if !crate::mav::mission::is_global(it.frame) {
        return Err(MAV_MISSION_UNSUPPORTED_FRAME);
    }
    if !(-900_000_000..=900_000_000).contains(&it.x) || it.x == 0 && it.y == 0 {
        return Err(MAV_MISSION_INVALID_PARAM5_X);
    }
    if !(-1_800_000_000..=1_800_000_000).contains(&it.y) {
        return Err(MAV_MISSION_INVALID_PARAM6_Y);
    }
    Ok(())
}

/// Checks one fence item.
pub fn validate_fence_item(it: &MISSION_ITEM_INT_DATA) -> Result<(), MavMissionResult> {
    use MavCmd::*;
    use MavMissionResult::*;
    match it.command {
        MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION | MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION => {
            if !(it.param1.is_finite()
                && it.param1 >= 3.0
                && it.param1 <= 255.0
                && it.param1.fract() == 0.0)
            {
                return Err(MAV_MISSION_INVALID_PARAM1);
            }
        }
        MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION | MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION => {
            if !(it.param1.is_finite() && it.param1 > 0.0 && it.param1 <= 100_000.0) {
                return Err(MAV_MISSION_INVALID_PARAM1);
            }
        }
        MAV_CMD_NAV_FENCE_RETURN_POINT => {}
        _ => return Err(MAV_MISSION_UNSUPPORTED),
    }
    global_position(it)
}

/// Checks a whole fence plan: each polygon's vertices are consecutive,
/// as many as each of them says, and there is at most one return point.
pub fn validate_fence_plan(items: &[MISSION_ITEM_INT_DATA]) -> Result<(), MavMissionResult> {
    use MavCmd::*;
    let mut i = 0;
    let mut returns = 0;
    while i < items.len() {
        let it = &items[i];
        match it.command {
            MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
            | MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION => {
                let n = it.param1 as usize;
                let group = items
                    .get(i..i + n)
                    .ok_or(MavMissionResult::MAV_MISSION_INVALID_PARAM1)?;
                if group
                    .iter()
                    .any(|v| v.command != it.command || v.param1 != it.param1)
                {
                    return Err(MavMissionResult::MAV_MISSION_INVALID_PARAM1);
                }
                i += n;
                continue;
            }
            MAV_CMD_NAV_FENCE_RETURN_POINT => returns += 1,
            _ => {}
        }
        i += 1;
    }
    if returns > 1 {
        return Err(MavMissionResult::MAV_MISSION_INVALID);
    }
    Ok(())
}

/// Checks one rally point.
pub fn validate_rally_item(it: &MISSION_ITEM_INT_DATA) -> Result<(), MavMissionResult> {
    if it.command != MavCmd::MAV_CMD_NAV_RALLY_POINT {
        return Err(MavMissionResult::MAV_MISSION_UNSUPPORTED);
    }
    global_position(it)?;
    if !it.z.is_finite() {
        return Err(MavMissionResult::MAV_MISSION_INVALID_PARAM7);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn item(cmd: MavCmd, p1: f32, lat: f64, lon: f64) -> MISSION_ITEM_INT_DATA {
        MISSION_ITEM_INT_DATA {
            command: cmd,
            param1: p1,
            x: (lat * 1e7) as i32,
            y: (lon * 1e7) as i32,
            frame: MavFrame::MAV_FRAME_GLOBAL,
            mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
            ..Default::default()
        }
    }

    /// Degrees as metres, 1e-4 degree = 10 m, for readable tests.
    fn local(lat: f64, lon: f64) -> Vec2 {
        Vec2::new(lat * 1e5, lon * 1e5)
    }

    #[test]
    fn polygons_circles_and_exclusions_combine_as_each_autopilot_does() {
        use MavCmd::*;
        let v = MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION;
        // A 100 m square at the origin, a 30 m circle at (150, 0) and a
        // 10 m exclusion circle at (50, 50).
        let plan = vec![
            item(v, 4.0, 0.0, 0.0001),
            item(v, 4.0, 0.001, 0.0001),
            item(v, 4.0, 0.001, 0.001),
            item(v, 4.0, 0.0, 0.001),
            item(MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 30.0, 0.0015, 0.0),
            item(MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 10.0, 0.0005, 0.0005),
            item(MAV_CMD_NAV_FENCE_RETURN_POINT, 0.0, 0.0002, 0.0002),
        ];
        for it in &plan {
            validate_fence_item(it).unwrap();
        }
        validate_fence_plan(&plan).unwrap();
        let f = Fence::from_items(&plan, local);
        assert_eq!(f.zones.len(), 3);
        assert_eq!(f.return_point, Some(Vec2::new(20.0, 20.0)));
        let square = Vec2::new(20.0, 80.0);
        let circle = Vec2::new(150.0, 5.0);
        let hole = Vec2::new(50.0, 52.0);
        // PX4: inside any inclusion zone is inside.
        assert_eq!(f.breach(square, Combine::Union), None);
        assert_eq!(f.breach(circle, Combine::Union), None);
        assert_eq!(
            f.breach(Vec2::new(300.0, 0.0), Combine::Union),
            Some("inclusion")
        );
        // ArduPilot: inside all of them, which these two never are together.
        assert_eq!(f.breach(square, Combine::Intersection), Some("inclusion"));
        assert_eq!(f.breach(hole, Combine::Union), Some("exclusion"));
    }

    #[test]
    fn bad_fence_plans_are_refused_with_the_field_at_fault() {
        use MavCmd::*;
        use MavMissionResult::*;
        let v = MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION;
        assert_eq!(
            validate_fence_item(&item(v, 2.0, 1.0, 1.0)),
            Err(MAV_MISSION_INVALID_PARAM1)
        );
        assert_eq!(
            validate_fence_item(&item(MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, -5.0, 1.0, 1.0)),
            Err(MAV_MISSION_INVALID_PARAM1)
        );
        assert_eq!(
            validate_fence_item(&item(v, 3.0, 95.0, 1.0)),
            Err(MAV_MISSION_INVALID_PARAM5_X)
        );
        assert_eq!(
            validate_fence_item(&item(MAV_CMD_NAV_WAYPOINT, 0.0, 1.0, 1.0)),
            Err(MAV_MISSION_UNSUPPORTED)
        );
        let mut local = item(v, 3.0, 1.0, 1.0);
        local.frame = MavFrame::MAV_FRAME_LOCAL_NED;
        assert_eq!(
            validate_fence_item(&local),
            Err(MAV_MISSION_UNSUPPORTED_FRAME)
        );
        // A polygon that says 4 vertices but has 3, or mixes its counts.
        let short = vec![
            item(v, 4.0, 1.0, 1.0),
            item(v, 4.0, 1.0, 1.1),
            item(v, 4.0, 1.1, 1.1),
        ];
        assert_eq!(validate_fence_plan(&short), Err(MAV_MISSION_INVALID_PARAM1));
        let mixed = vec![
            item(v, 3.0, 1.0, 1.0),
            item(v, 4.0, 1.0, 1.1),
            item(v, 3.0, 1.1, 1.1),
        ];
        assert_eq!(validate_fence_plan(&mixed), Err(MAV_MISSION_INVALID_PARAM1));
        let r = item(MAV_CMD_NAV_FENCE_RETURN_POINT, 0.0, 1.0, 1.0);
        assert_eq!(
            validate_fence_plan(&[r.clone(), r]),
            Err(MAV_MISSION_INVALID)
        );
        let mut rally = item(MAV_CMD_NAV_RALLY_POINT, 0.0, 1.0, 1.0);
        assert_eq!(validate_rally_item(&rally), Ok(()));
        rally.z = f32::NAN;
        assert_eq!(validate_rally_item(&rally), Err(MAV_MISSION_INVALID_PARAM7));
    }
}
