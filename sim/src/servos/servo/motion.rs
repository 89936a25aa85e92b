//! The motion model of one servo: lazy, exact integration between packets
//! (acceleration ramp, then constant velocity, in velocity or position
//! mode) and the timed events on the way (Bus Watchdog trip, mechanical
//! stop, overload after pushing into a stop). The control-table memory it
//! reads and writes is the parent module's.

use std::time::Duration;

use super::*;

impl Servo {
    /// Advance the model to `now`, firing every timed event on the way.
    pub fn advance(&mut self, now: Duration, log: &mut Vec<GoalRecord>) {
        while self.t < now {
            if !self.torque_on() {
                self.vel = 0.0;
                self.t = now;
                break;
            }
            let wd = self.mem[addr::BUS_WATCHDOG as usize];
            let wd_deadline = (!self.watchdog_tripped && wd > 0 && wd <= 127)
                .then(|| self.last_instruction + WATCHDOG_UNIT * wd as u32);
            let ol_deadline = self.push_since.map(|t| t + OVERLOAD_AFTER);
            let mut horizon = now;
            for d in [wd_deadline, ol_deadline].into_iter().flatten() {
                horizon = horizon.min(d.max(self.t));
            }
            self.t = self.integrate(horizon);
            if Some(self.t) == wd_deadline && !self.watchdog_tripped {
                self.trip_watchdog(log);
            }
            if self.push_since.is_some() && Some(self.t) == ol_deadline {
                self.set_hardware_error(hw_error::OVERLOAD);
            }
        }
        self.sync_present(now.max(self.t));
    }

    pub(super) fn trip_watchdog(&mut self, log: &mut Vec<GoalRecord>) {
        self.watchdog_tripped = true;
        self.mem[addr::BUS_WATCHDOG as usize] = 0xFF;
        put(&mut self.mem, addr::GOAL_VELOCITY, 4, 0);
        put(&mut self.mem, addr::GOAL_PWM, 2, 0);
        put(&mut self.mem, addr::GOAL_CURRENT, 2, 0);
        let gp = self.pos.round() as i64;
        put(&mut self.mem, addr::GOAL_POSITION, 4, gp);
        log.push(GoalRecord {
            time: self.t,
            id: self.id(),
            item: GoalItem::Velocity,
            value: 0,
            applied: true,
            source: GoalSource::Watchdog,
        });
        self.settle_instant();
    }

    /// With Profile Acceleration 0 the velocity follows a new goal at once
    /// (not only at the next integration step), so a read at the same
    /// instant already sees it.
    pub(super) fn settle_instant(&mut self) {
        if self.torque_on()
            && self.mem[addr::OPERATING_MODE as usize] == 1
            && self.accel().is_infinite()
        {
            let goal = self.val(addr::GOAL_VELOCITY) as f64;
            let pushing = self.init.stops.is_some_and(|(lo, hi)| {
                (self.pos >= hi && goal > 0.0) || (self.pos <= lo && goal < 0.0)
            });
            self.vel = if pushing { 0.0 } else { goal };
        }
    }

    /// Latch hardware error bits; torque off if the Shutdown item says so.
    pub fn set_hardware_error(&mut self, bits: u8) {
        self.mem[addr::HARDWARE_ERROR_STATUS as usize] |= bits;
        if bits & self.mem[addr::SHUTDOWN as usize] != 0 {
            self.mem[addr::TORQUE_ENABLE as usize] = 0;
            self.vel = 0.0;
            self.push_since = None;
        }
    }

    /// Integrate from `self.t` toward `until`; returns the time reached
    /// (earlier than `until` when a mechanical stop was hit, so the caller
    /// can schedule the overload deadline).
    pub(super) fn integrate(&mut self, until: Duration) -> Duration {
        let mode = self.mem[addr::OPERATING_MODE as usize];
        match mode {
            1 => self.integrate_velocity(until),
            3..=5 => {
                self.integrate_position(until);
                until
            }
            _ => {
                self.vel = 0.0;
                until
            }
        }
    }

    pub(super) fn accel(&self) -> f64 {
        let a = self.val(addr::PROFILE_ACCELERATION) as f64;
        if a <= 0.0 {
            f64::INFINITY
        } else {
            a * VEL_UNITS_PER_S_PER_ACCEL_UNIT
        }
    }

    pub(super) fn integrate_velocity(&mut self, until: Duration) -> Duration {
        let goal = self.val(addr::GOAL_VELOCITY) as f64;
        let total = (until - self.t).as_secs_f64();
        // Stuck in a stop, pushing into it?
        if let Some((lo, hi)) = self.init.stops {
            let pushing = (self.pos >= hi && goal > 0.0) || (self.pos <= lo && goal < 0.0);
            if pushing {
                self.vel = 0.0;
                if self.push_since.is_none() {
                    self.push_since = Some(self.t);
                    return self.t;
                }
                return until;
            }
            self.push_since = None;
        }
        let a = self.accel();
        let dv = goal - self.vel;
        let ramp_t = if a.is_infinite() {
            0.0
        } else {
            (dv.abs() / a).min(total)
        };
        if a.is_infinite() {
            self.vel = goal;
        }
        let acc = if ramp_t > 0.0 { dv.signum() * a } else { 0.0 };
        let ramp_completes = a.is_infinite() || dv.abs() / a <= total;
        // Phase 1: ramp; phase 2: constant.
        let mut offset = 0.0;
        for (dur, acc) in [(ramp_t, acc), (total - ramp_t, 0.0)] {
            if dur <= 0.0 {
                continue;
            }
            let v0 = self.vel;
            let k = TICKS_PER_S_PER_VEL_UNIT;
            let p_at = |t: f64| k * (v0 * t + 0.5 * acc * t * t);
            let end = p_at(dur);
            if let Some((lo, hi)) = self.init.stops {
                // Extremes within the phase: the end, or the turning point
                // when the ramp reverses the velocity.
                let mut max_rel = end.max(0.0);
                let mut min_rel = end.min(0.0);
                if acc != 0.0 {
                    let t_ext = -v0 / acc;
                    if t_ext > 0.0 && t_ext < dur {
                        max_rel = max_rel.max(p_at(t_ext));
                        min_rel = min_rel.min(p_at(t_ext));
                    }
                }
                let mut hit: Option<(f64, f64)> = None;
                for (beyond, limit) in
                    [(self.pos + max_rel > hi, hi), (self.pos + min_rel < lo, lo)]
                {
                    if !beyond {
                        continue;
                    }
                    if let Some(th) = first_crossing(self.pos, v0 * k, acc * k, limit, dur)
                        && hit.is_none_or(|(t, _)| th < t)
                    {
                        hit = Some((th, limit));
                    }
                }
                if let Some((th, limit)) = hit {
                    self.pos = limit;
                    self.vel = 0.0;
                    let at = self.t.as_secs_f64() + offset + th;
                    return Duration::from_secs_f64(at).clamp(self.t, until);
                }
            }
            self.pos += end;
            if let Some((lo, hi)) = self.init.stops {
                // Rounding must never carry the joint through a stop.
                self.pos = self.pos.clamp(lo, hi);
            }
            self.vel = v0 + acc * dur;
            if acc != 0.0 && (ramp_completes || (self.vel - goal) * dv.signum() > 0.0) {
                self.vel = goal;
            }
            offset += dur;
        }
        until
    }

    /// Good enough for homing: trapezoidal approach to Goal Position in
    /// 1 ms steps, Profile Velocity (or Velocity Limit when 0) as cruise speed.
    pub(super) fn integrate_position(&mut self, until: Duration) {
        const STEP: f64 = 0.001;
        let goal = self.val(addr::GOAL_POSITION) as f64;
        let pv = self.val(addr::PROFILE_VELOCITY) as f64;
        let vmax = if pv > 0.0 {
            pv
        } else {
            (self.val(addr::VELOCITY_LIMIT) as f64).max(1.0)
        } * TICKS_PER_S_PER_VEL_UNIT;
        let a = self.accel() * TICKS_PER_S_PER_VEL_UNIT;
        let mut remaining = (until - self.t).as_secs_f64();
        let mut v = self.vel * TICKS_PER_S_PER_VEL_UNIT;
        while remaining > 0.0 {
            let dt = remaining.min(STEP);
            remaining -= dt;
            let d = goal - self.pos;
            let v_des = d.signum() * vmax.min((2.0 * a * d.abs()).sqrt()).min(d.abs() / dt);
            let dv = v_des - v;
            v += dv.clamp(-a * dt, a * dt);
            self.pos += v * dt;
            if (goal - self.pos).abs() < 0.5 && v.abs() < a * dt + 1.0 {
                self.pos = goal;
                v = 0.0;
            }
            if let Some((lo, hi)) = self.init.stops
                && (self.pos > hi || self.pos < lo)
            {
                self.pos = self.pos.clamp(lo, hi);
                v = 0.0;
            }
        }
        self.vel = v / TICKS_PER_S_PER_VEL_UNIT;
    }

    pub(super) fn sync_present(&mut self, now: Duration) {
        let p = self.pos.round() as i64;
        let v = self.vel.round() as i64;
        put(&mut self.mem, addr::PRESENT_POSITION, 4, p);
        put(&mut self.mem, addr::PRESENT_VELOCITY, 4, v);
        put(&mut self.mem, addr::VELOCITY_TRAJECTORY, 4, v);
        put(&mut self.mem, addr::POSITION_TRAJECTORY, 4, p);
        let thr = self.val(addr::MOVING_THRESHOLD);
        self.mem[addr::MOVING as usize] = (v.abs() > thr) as u8;
        let tick = (now.as_millis() % 32768) as i64;
        put(&mut self.mem, addr::REALTIME_TICK, 2, tick);
    }
}

/// Earliest t in (0, dur] with p0 + v t + a t²/2 = limit.
fn first_crossing(p0: f64, v: f64, a: f64, limit: f64, dur: f64) -> Option<f64> {
    let c = p0 - limit;
    let roots: Vec<f64> = if a.abs() < 1e-12 {
        if v.abs() < 1e-12 {
            vec![]
        } else {
            vec![-c / v]
        }
    } else {
        let disc = v * v - 2.0 * a * c;
        if disc < 0.0 {
            vec![]
        } else {
            let s = disc.sqrt();
            vec![(-v - s) / a, (-v + s) / a]
        }
    };
    roots
        .into_iter()
        .filter(|t| *t > 1e-12 && *t <= dur + 1e-12)
        .fold(None, |m: Option<f64>, t| Some(m.map_or(t, |m| m.min(t))))
}
