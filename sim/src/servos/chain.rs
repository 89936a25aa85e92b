//! The servo chain: instruction dispatch (unicast / broadcast / sync / bulk)
//! and fault application. The pty transport that serves it is transport.rs.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use super::protocol::{self, BROADCAST_ID, ParseEvent, inst, status_error as se};
use super::servo::{GoalRecord, Servo, ServoInit, rad_to_ticks};
use super::{ArmState, SimError};
use crate::TimeSource;
use crate::fault::{Fault, FaultStats, ReplyFate, WireFaults};

/// ROBOTIS joint limits of the OpenMANIPULATOR-X (rad), joints 1..4.
pub const OMX_JOINT_LIMITS: [(f64, f64); 4] = [
    (-std::f64::consts::PI, std::f64::consts::PI),
    (-1.5, 1.5),
    (-1.5, 1.4),
    (-1.7, 1.97),
];

/// Configuration of the mock chain.
#[derive(Debug, Clone)]
pub struct ChainConfig {
    /// Servo ids on the bus (joints in order, and the gripper if listed).
    pub ids: Vec<u8>,
    /// Which of `ids` is the gripper (not a joint: no stops, not in `ArmState`).
    pub gripper_id: Option<u8>,
    /// Baud rate the servos are configured for (Baud Rate item, wire pacing).
    pub baud: u32,
    /// Sleep each reply's wire time (10 bits per byte at `baud`).
    pub pace_wire: bool,
    /// Honour Return Delay Time with real sleeps (real-time runs only: in
    /// lockstep, simulated time does not advance while the mock sleeps).
    pub realtime_delays: bool,
    /// Initial joint angles (rad, ROBOTIS signs), one per joint id; missing
    /// entries are 0.
    pub initial_angles: Vec<f64>,
    /// Initial gripper angle (rad).
    pub gripper_angle: f64,
    /// Return Delay Time (2 µs units) the chain is configured with; the
    /// XM430 factory value is 250, the OMX setup uses 0.
    pub return_delay: u8,
    /// Mechanical stops per joint (rad), in joint order; joints beyond the
    /// list have none.
    pub joint_limits: Vec<(f64, f64)>,
    /// Optional symlink to the slave tty, removed on shutdown.
    pub link: Option<PathBuf>,
    /// Most goal records kept (oldest dropped first) so long runs stay
    /// bounded: 200 Hz × 4 joints fills the default in about 20 minutes.
    pub goal_log_capacity: usize,
    /// SCHED_FIFO priority of the serving thread (None: normal
    /// scheduling). The simulated servos stand for hardware of their own:
    /// in a real-time run whose control thread is real-time, they must not
    /// wait behind the daemon's vision thread for a core. Falls back to
    /// normal scheduling with a warning where not permitted.
    pub rt_priority: Option<u8>,
}

impl Default for ChainConfig {
    fn default() -> Self {
        Self {
            ids: vec![11, 12, 13, 14, 15],
            gripper_id: Some(15),
            baud: 1_000_000,
            pace_wire: false,
            realtime_delays: false,
            initial_angles: vec![0.0; 4],
            gripper_angle: 0.0,
            return_delay: 0,
            joint_limits: OMX_JOINT_LIMITS.to_vec(),
            link: None,
            goal_log_capacity: 1_000_000,
            rt_priority: None,
        }
    }
}

impl ChainConfig {
    /// Joint ids (configured order, gripper excluded).
    pub fn joint_ids(&self) -> Vec<u8> {
        self.ids
            .iter()
            .copied()
            .filter(|id| Some(*id) != self.gripper_id)
            .collect()
    }

    fn validate(&self) -> Result<(), SimError> {
        if self.ids.is_empty() {
            return Err(SimError::Config("ids must not be empty".into()));
        }
        for (i, id) in self.ids.iter().enumerate() {
            if *id > 252 {
                return Err(SimError::Config(format!("servo id {id} > 252")));
            }
            if self.ids[..i].contains(id) {
                return Err(SimError::Config(format!("servo id {id} listed twice")));
            }
        }
        if let Some(g) = self.gripper_id
            && !self.ids.contains(&g)
        {
            return Err(SimError::Config(format!(
                "gripper id {g} is not among the ids {:?}",
                self.ids
            )));
        }
        baud_index(self.baud)?;
        for (j, (lo, hi)) in self.joint_limits.iter().enumerate() {
            if lo.partial_cmp(hi) != Some(std::cmp::Ordering::Less) {
                return Err(SimError::Config(format!(
                    "joint {} limits [{lo}, {hi}] are empty",
                    j + 1
                )));
            }
        }
        Ok(())
    }
}

/// Baud Rate item value for a baud rate.
pub fn baud_index(baud: u32) -> Result<u8, SimError> {
    const RATES: [u32; 8] = [
        9600, 57600, 115_200, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 4_500_000,
    ];
    RATES
        .iter()
        .position(|r| *r == baud)
        .map(|i| i as u8)
        .ok_or_else(|| SimError::Config(format!("baud {baud} is not an XM430 rate {RATES:?}")))
}

/// One reply ready for the wire.
#[derive(Debug, Clone)]
pub(crate) struct OutReply {
    pub bytes: Vec<u8>,
    pub return_delay: Duration,
    pub fate: ReplyFate,
}

#[derive(Debug)]
pub(crate) struct ChainState {
    pub(super) servos: Vec<Servo>,
    joint_ids: Vec<u8>,
    pub(super) goal_log: Vec<GoalRecord>,
    goal_log_capacity: usize,
    wire: WireFaults,
    scheduled: VecDeque<(Duration, Fault)>,
    /// Latest time the whole chain was advanced to.
    t: Duration,
}

/// What the serving thread, the fault handle and the arm handle share.
pub(crate) struct Shared {
    state: Mutex<ChainState>,
    time: Arc<dyn TimeSource>,
}

impl std::fmt::Debug for Shared {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Shared").finish_non_exhaustive()
    }
}

impl Shared {
    pub(super) fn new(cfg: &ChainConfig, time: Arc<dyn TimeSource>) -> Result<Self, SimError> {
        cfg.validate()?;
        let now = time.now();
        let joint_ids = cfg.joint_ids();
        let baud = baud_index(cfg.baud)?;
        let servos = cfg
            .ids
            .iter()
            .map(|&id| {
                let joint = joint_ids.iter().position(|j| *j == id);
                let angle = match joint {
                    Some(j) => cfg.initial_angles.get(j).copied().unwrap_or(0.0),
                    None => cfg.gripper_angle,
                };
                let stops = joint
                    .and_then(|j| cfg.joint_limits.get(j))
                    .map(|(lo, hi)| (rad_to_ticks(*lo), rad_to_ticks(*hi)));
                Servo::new(
                    ServoInit {
                        id,
                        baud_index: baud,
                        return_delay: cfg.return_delay,
                        angle,
                        stops,
                    },
                    now,
                )
            })
            .collect();
        Ok(Self {
            state: Mutex::new(ChainState {
                servos,
                joint_ids,
                goal_log: Vec::new(),
                goal_log_capacity: cfg.goal_log_capacity.max(1),
                wire: WireFaults::default(),
                scheduled: VecDeque::new(),
                t: now,
            }),
            time,
        })
    }

    fn lock(&self) -> MutexGuard<'_, ChainState> {
        // A panic while holding the lock cannot leave the model half-updated
        // in a way worse than stopping; keep serving.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Lock and bring everything to `now` (scheduled faults at their instants).
    pub(super) fn at_now(&self) -> (MutexGuard<'_, ChainState>, Duration) {
        let now = self.time.now();
        let mut st = self.lock();
        st.catch_up(now);
        let t = now.max(st.t);
        (st, t)
    }

    pub fn apply_fault_now(&self, fault: Fault) {
        let (mut st, now) = self.at_now();
        st.apply_fault(&fault, now);
    }

    pub fn schedule_fault(&self, at: Duration, fault: Fault) {
        let mut st = self.lock();
        let pos = st.scheduled.partition_point(|(t, _)| *t <= at);
        st.scheduled.insert(pos, (at, fault));
    }

    pub fn fault_stats(&self) -> FaultStats {
        self.lock().wire.stats
    }

    pub(super) fn process(&self, ev: ParseEvent) -> Vec<OutReply> {
        let (mut st, now) = self.at_now();
        let out = st.handle(ev, now);
        st.trim_log();
        out
    }
}

impl ChainState {
    /// Drop the oldest goal records beyond the capacity (in batches, so the
    /// cost is amortised).
    fn trim_log(&mut self) {
        let cap = self.goal_log_capacity;
        if self.goal_log.len() > cap + cap / 4 {
            let excess = self.goal_log.len() - cap;
            self.goal_log.drain(..excess);
        }
    }

    fn catch_up(&mut self, now: Duration) {
        while let Some((at, _)) = self.scheduled.front() {
            if *at > now {
                break;
            }
            let (at, fault) = self.scheduled.pop_front().expect("front exists");
            let at = at.max(self.t);
            self.advance_all(at);
            self.apply_fault(&fault, at);
        }
        self.advance_all(now);
    }

    fn advance_all(&mut self, now: Duration) {
        let now = now.max(self.t);
        for s in &mut self.servos {
            s.advance(now, &mut self.goal_log);
        }
        self.t = now;
    }

    fn apply_fault(&mut self, fault: &Fault, now: Duration) {
        if self.wire.apply(fault) {
            return;
        }
        match fault {
            Fault::HardwareError { id, bits } => {
                if let Some(s) = self.servo_mut(*id) {
                    s.set_hardware_error(*bits);
                }
            }
            Fault::Reboot { id } => {
                if let Some(i) = self.index_of(*id) {
                    self.servos[i].reboot(now, &mut self.goal_log);
                }
            }
            _ => {}
        }
    }

    fn index_of(&self, id: u8) -> Option<usize> {
        self.servos.iter().position(|s| s.id() == id)
    }

    fn servo_mut(&mut self, id: u8) -> Option<&mut Servo> {
        self.servos.iter_mut().find(|s| s.id() == id)
    }

    /// Indices of the servos that can hear `id` (plugged in), in id order.
    fn targets(&mut self, id: u8) -> Vec<usize> {
        let mut idx: Vec<usize> = (0..self.servos.len())
            .filter(|&i| id == BROADCAST_ID || self.servos[i].id() == id)
            .collect();
        idx.sort_by_key(|&i| self.servos[i].id());
        let before = idx.len();
        idx.retain(|&i| !self.wire.is_unplugged(self.servos[i].id()));
        if idx.len() < before {
            self.wire.note_ignored();
        }
        idx
    }

    /// A plugged-in servo by id, for sync/bulk lists.
    fn listed(&mut self, id: u8) -> Option<usize> {
        let i = self.index_of(id)?;
        if self.wire.is_unplugged(id) {
            self.wire.note_ignored();
            return None;
        }
        Some(i)
    }

    fn status(&mut self, i: usize, error: u8, data: &[u8], is_read: bool) -> Option<OutReply> {
        let id = self.servos[i].id();
        self.status_as(i, id, error, data, is_read)
    }

    /// A status from servo `i` under `id` (the id the instruction reached
    /// it by: an ID write or factory reset answers from the old id, as the
    /// status goes out before the change takes effect).
    fn status_as(
        &mut self,
        i: usize,
        id: u8,
        error: u8,
        data: &[u8],
        is_read: bool,
    ) -> Option<OutReply> {
        let s = &self.servos[i];
        // Status Return Level: 0 ping only, 1 ping + read, 2 all.
        let level = s.status_return_level();
        if level == 0 || (level == 1 && !is_read) {
            return None;
        }
        Some(self.reply_as(i, id, error, data))
    }

    fn reply(&mut self, i: usize, error: u8, data: &[u8]) -> OutReply {
        let id = self.servos[i].id();
        self.reply_as(i, id, error, data)
    }

    fn reply_as(&mut self, i: usize, id: u8, error: u8, data: &[u8]) -> OutReply {
        let s = &self.servos[i];
        let err = error | s.alert();
        let return_delay = Duration::from_micros(2 * s.return_delay() as u64);
        let fate = self.wire.reply_fate(id);
        OutReply {
            bytes: protocol::encode_status(id, err, data),
            return_delay,
            fate,
        }
    }

    fn handle(&mut self, ev: ParseEvent, now: Duration) -> Vec<OutReply> {
        match ev {
            ParseEvent::CrcError { id, instruction } => {
                if id == BROADCAST_ID || instruction == protocol::STATUS_INSTRUCTION {
                    return Vec::new();
                }
                let t = self.targets(id);
                t.into_iter()
                    .filter_map(|i| self.status(i, se::CRC, &[], false))
                    .collect()
            }
            ParseEvent::Packet(p) => {
                if p.instruction == protocol::STATUS_INSTRUCTION {
                    return Vec::new();
                }
                self.instruction(p.id, p.instruction, &p.params, now)
            }
        }
    }

    fn instruction(&mut self, id: u8, ins: u8, params: &[u8], now: Duration) -> Vec<OutReply> {
        let broadcast = id == BROADCAST_ID;
        let mut out = Vec::new();
        match ins {
            inst::SYNC_READ | inst::SYNC_WRITE | inst::BULK_READ | inst::BULK_WRITE => {
                if broadcast {
                    self.multi(ins, params, now, &mut out);
                }
                return out;
            }
            _ => {}
        }
        let targets = self.targets(id);
        for &i in &targets {
            self.servos[i].heard(now);
        }
        for i in targets {
            let reply = self.unicast(i, ins, params, broadcast, now);
            out.extend(reply);
        }
        out
    }

    /// One servo executing a non-sync instruction; `broadcast` suppresses
    /// the status except for ping.
    fn unicast(
        &mut self,
        i: usize,
        ins: u8,
        params: &[u8],
        broadcast: bool,
        now: Duration,
    ) -> Option<OutReply> {
        let log = &mut self.goal_log;
        let s = &mut self.servos[i];
        let id_before = s.id();
        let u16_at = |k: usize| u16::from_le_bytes([params[k], params[k + 1]]);
        let (result, data, is_read): (Result<(), u8>, Vec<u8>, bool) = match ins {
            inst::PING => {
                if !params.is_empty() {
                    (Err(se::DATA_LENGTH), vec![], true)
                } else {
                    // Ping is always answered, whatever the Status Return Level.
                    let mut d = s.read(0, 2).unwrap_or_default();
                    d.extend(s.read(6, 1).unwrap_or_default());
                    return Some(self.reply(i, 0, &d));
                }
            }
            inst::READ => {
                if broadcast {
                    return None;
                }
                if params.len() != 4 {
                    (Err(se::DATA_LENGTH), vec![], true)
                } else {
                    match s.read(u16_at(0), u16_at(2)) {
                        Ok(d) => (Ok(()), d, true),
                        Err(e) => (Err(e), vec![], true),
                    }
                }
            }
            inst::WRITE | inst::REG_WRITE => {
                if params.len() < 3 {
                    (Err(se::DATA_LENGTH), vec![], false)
                } else if ins == inst::WRITE {
                    (s.write(u16_at(0), &params[2..], now, log), vec![], false)
                } else {
                    (
                        s.reg_write(u16_at(0), &params[2..], now, log),
                        vec![],
                        false,
                    )
                }
            }
            inst::ACTION => {
                let r = if params.is_empty() {
                    s.action(now, log)
                } else {
                    Err(se::DATA_LENGTH)
                };
                (r, vec![], false)
            }
            inst::REBOOT => {
                s.reboot(now, log);
                (Ok(()), vec![], false)
            }
            inst::FACTORY_RESET => {
                let option = params.first().copied().unwrap_or(0xFF);
                if params.len() > 1 || ![0x01, 0x02, 0xFF].contains(&option) {
                    (Err(se::DATA_RANGE), vec![], false)
                } else if broadcast && option == 0xFF {
                    // e-Manual: Reset All is not executed for the broadcast id.
                    return None;
                } else {
                    s.factory_reset(option, now, log);
                    (Ok(()), vec![], false)
                }
            }
            _ => (Err(se::INSTRUCTION), vec![], false),
        };
        if broadcast {
            return None;
        }
        let error = result.err().unwrap_or(0);
        self.status_as(i, id_before, error, &data, is_read)
    }

    fn multi(&mut self, ins: u8, params: &[u8], now: Duration, out: &mut Vec<OutReply>) {
        let u16_at = |k: usize| u16::from_le_bytes([params[k], params[k + 1]]);
        match ins {
            inst::SYNC_READ => {
                if params.len() < 5 {
                    return;
                }
                let (a, len) = (u16_at(0), u16_at(2));
                for &id in &params[4..] {
                    let Some(i) = self.listed(id) else { continue };
                    self.servos[i].heard(now);
                    let (err, d) = match self.servos[i].read(a, len) {
                        Ok(d) => (0, d),
                        Err(e) => (e, vec![]),
                    };
                    out.extend(self.status(i, err, &d, true));
                }
            }
            inst::SYNC_WRITE => {
                if params.len() < 5 {
                    return;
                }
                let (a, len) = (u16_at(0), u16_at(2) as usize);
                let body = &params[4..];
                if len == 0 || !body.len().is_multiple_of(len + 1) {
                    return;
                }
                for chunk in body.chunks(len + 1) {
                    let Some(i) = self.listed(chunk[0]) else {
                        continue;
                    };
                    self.servos[i].heard(now);
                    let _ = self.servos[i].write(a, &chunk[1..], now, &mut self.goal_log);
                }
            }
            inst::BULK_READ => {
                if params.is_empty() || !params.len().is_multiple_of(5) {
                    return;
                }
                for c in params.chunks(5) {
                    let Some(i) = self.listed(c[0]) else { continue };
                    self.servos[i].heard(now);
                    let a = u16::from_le_bytes([c[1], c[2]]);
                    let len = u16::from_le_bytes([c[3], c[4]]);
                    let (err, d) = match self.servos[i].read(a, len) {
                        Ok(d) => (0, d),
                        Err(e) => (e, vec![]),
                    };
                    out.extend(self.status(i, err, &d, true));
                }
            }
            inst::BULK_WRITE => {
                let mut k = 0;
                while k + 5 <= params.len() {
                    let id = params[k];
                    let a = u16::from_le_bytes([params[k + 1], params[k + 2]]);
                    let len = u16::from_le_bytes([params[k + 3], params[k + 4]]) as usize;
                    let end = k + 5 + len;
                    if end > params.len() {
                        return;
                    }
                    if let Some(i) = self.listed(id) {
                        self.servos[i].heard(now);
                        let data = &params[k + 5..end];
                        let _ = self.servos[i].write(a, data, now, &mut self.goal_log);
                    }
                    k = end;
                }
            }
            _ => {}
        }
    }
}

/// The in-process view of the mock arm's true joint state.
#[derive(Debug, Clone)]
pub struct ChainArm {
    pub(super) shared: Arc<Shared>,
}

impl ArmState for ChainArm {
    fn joint_angles(&self) -> Vec<f64> {
        let (st, _) = self.shared.at_now();
        st.joint_ids
            .iter()
            .filter_map(|id| st.servos.iter().find(|s| s.id() == *id))
            .map(|s| s.position_rad())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::StepClock;
    use crate::servos::protocol::{encode_instruction, parse_all};

    fn shared() -> (Arc<StepClock>, Shared) {
        let t = Arc::new(StepClock::new());
        let s = Shared::new(&ChainConfig::default(), t.clone()).unwrap();
        (t, s)
    }

    fn run(s: &Shared, pkt: &[u8]) -> Vec<protocol::Packet> {
        let mut out = Vec::new();
        for ev in parse_all(pkt) {
            for r in s.process(ev) {
                if r.fate.drop {
                    continue;
                }
                for e in parse_all(&r.bytes) {
                    if let ParseEvent::Packet(p) = e {
                        out.push(p);
                    }
                }
            }
        }
        out
    }

    #[test]
    fn goal_log_is_bounded() {
        let t = Arc::new(StepClock::new());
        let cfg = ChainConfig {
            goal_log_capacity: 8,
            ..ChainConfig::default()
        };
        let s = Shared::new(&cfg, t).unwrap();
        for v in 0..40i32 {
            let mut p = vec![104, 0];
            p.extend_from_slice(&v.to_le_bytes());
            run(&s, &encode_instruction(11, inst::WRITE, &p));
        }
        let st = s.lock();
        assert!(st.goal_log.len() <= 10);
        assert_eq!(st.goal_log.last().unwrap().value, 39);
    }

    #[test]
    fn broadcast_ping_answers_in_id_order() {
        let (_t, s) = shared();
        let r = run(&s, &encode_instruction(BROADCAST_ID, inst::PING, &[]));
        let ids: Vec<u8> = r.iter().map(|p| p.id).collect();
        assert_eq!(ids, [11, 12, 13, 14, 15]);
        assert_eq!(r[0].status_data(), [0xFC, 0x03, 46]);
    }

    #[test]
    fn broadcast_write_is_silent_but_applied() {
        let (_t, s) = shared();
        let r = run(
            &s,
            &encode_instruction(BROADCAST_ID, inst::WRITE, &[65, 0, 1]),
        );
        assert!(r.is_empty());
        let r = run(&s, &encode_instruction(12, inst::READ, &[65, 0, 1, 0]));
        assert_eq!(r[0].status_data(), [1]);
    }

    #[test]
    fn unknown_instruction_and_bad_lengths() {
        let (_t, s) = shared();
        let r = run(&s, &encode_instruction(11, 0x42, &[]));
        assert_eq!(r[0].status_error(), Some(se::INSTRUCTION));
        let r = run(&s, &encode_instruction(11, inst::READ, &[0, 0, 2]));
        assert_eq!(r[0].status_error(), Some(se::DATA_LENGTH));
        // Half of a 4-byte item.
        let r = run(&s, &encode_instruction(11, inst::WRITE, &[104, 0, 1, 0]));
        assert_eq!(r[0].status_error(), Some(se::DATA_LENGTH));
        // Read-only item.
        let r = run(
            &s,
            &encode_instruction(11, inst::WRITE, &[132, 0, 1, 0, 0, 0]),
        );
        assert_eq!(r[0].status_error(), Some(se::ACCESS));
        // Action without reg write.
        let r = run(&s, &encode_instruction(11, inst::ACTION, &[]));
        assert_eq!(r[0].status_error(), Some(se::INSTRUCTION));
    }
}
