//! `ibvsd doctor`: pre-flight checks of a robot machine. Each check says
//! ok / problem / n.a., what it found, and how to fix a problem. The
//! checks only look (stat, sysfs, ping, V4L2 queries, getrlimit): nothing
//! is written to a servo or a device, and nothing here panics on a missing
//! or odd device — a missing device is exactly what it must report.

use std::ffi::CString;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

use crate::config::{CameraSource, Config, DetectorKind, PixelFormat, ServoBackend};
use crate::servo::control_table as ct;

/// Outcome of one check.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// Fine.
    Ok,
    /// Must be fixed before a run on the robot.
    Problem,
    /// Not applicable here (e.g. no port to ask servos on).
    Skipped,
}

/// One check's report.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Check {
    /// Short name, e.g. "serial device".
    pub name: String,
    /// Outcome.
    pub status: Status,
    /// What was found.
    pub detail: String,
    /// How to fix a problem.
    pub fix: Option<String>,
}

impl Check {
    fn ok(name: &str, detail: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            status: Status::Ok,
            detail: detail.into(),
            fix: None,
        }
    }

    fn problem(name: &str, detail: impl Into<String>, fix: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            status: Status::Problem,
            detail: detail.into(),
            fix: Some(fix.into()),
        }
    }

    fn skipped(name: &str, detail: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            status: Status::Skipped,
            detail: detail.into(),
            fix: None,
        }
    }

    /// `[ok] name: detail` plus an indented `fix:` line for problems.
    pub fn render(&self) -> String {
        let tag = match self.status {
            Status::Ok => "ok     ",
            Status::Problem => "PROBLEM",
            Status::Skipped => "n.a.   ",
        };
        let mut s = format!("[{tag}] {}: {}", self.name, self.detail);
        if let Some(f) = &self.fix {
            s.push_str(&format!("\n          fix: {f}"));
        }
        s
    }
}

/// Where the checks look (overridable so tests can point them elsewhere).
#[derive(Debug, Clone, PartialEq)]
pub struct Paths {
    /// sysfs folder of USB serial devices (FTDI latency timers).
    pub usb_serial_sysfs: PathBuf,
    /// iceoryx2's shared-memory folder.
    pub shm: PathBuf,
    /// iceoryx2's folder of service files.
    pub iceoryx_dir: PathBuf,
    /// The udev rule shipped for the U2D2.
    pub udev_rule: &'static str,
}

impl Default for Paths {
    fn default() -> Self {
        Self {
            usb_serial_sysfs: PathBuf::from("/sys/bus/usb-serial/devices"),
            shm: PathBuf::from("/dev/shm"),
            iceoryx_dir: PathBuf::from("/tmp/iceoryx2"),
            udev_rule: "systemd/99-ibvsd-u2d2.rules",
        }
    }
}

/// Firmware from which the XM430 has the Bus Watchdog (address 98).
pub const MIN_WATCHDOG_FIRMWARE: u8 = 38;

/// Run every check for `cfg`.
pub fn run_all(cfg: &Config, paths: &Paths) -> Vec<Check> {
    let mut out = Vec::new();
    let serial = check_serial(cfg);
    let port_usable = serial.status == Status::Ok;
    out.push(serial);
    out.push(check_latency(cfg, paths));
    if port_usable {
        out.extend(check_servos(cfg));
    } else {
        out.push(Check::skipped(
            "servos",
            format!(
                "not asked: no usable serial port at {} (see above)",
                cfg.servo.port.display()
            ),
        ));
    }
    out.push(check_video(cfg));
    out.extend(check_rt(cfg));
    out.push(check_onnx(cfg));
    out.push(check_model(cfg));
    out.extend(check_iceoryx(paths));
    out
}

/// True when the effective user may read and write `path`.
fn accessible(path: &Path) -> bool {
    let Ok(c) = CString::new(path.as_os_str().as_encoded_bytes()) else {
        return false;
    };
    // SAFETY: access(2) reads a NUL-terminated path; no memory is shared.
    unsafe { libc::access(c.as_ptr(), libc::R_OK | libc::W_OK) == 0 }
}

/// Name of group `gid` (from /etc/group), or the number.
fn group_name(gid: u32) -> String {
    std::fs::read_to_string("/etc/group")
        .ok()
        .and_then(|t| {
            t.lines().find_map(|l| {
                let f: Vec<&str> = l.split(':').collect();
                (f.len() >= 3 && f[2] == gid.to_string()).then(|| f[0].to_string())
            })
        })
        .unwrap_or_else(|| gid.to_string())
}

/// The calling process's supplementary groups plus its effective group.
fn my_groups() -> Vec<u32> {
    // SAFETY: getgroups with a correctly sized buffer.
    let n = unsafe { libc::getgroups(0, std::ptr::null_mut()) };
    let mut g = vec![0 as libc::gid_t; n.max(0) as usize];
    let m = unsafe { libc::getgroups(n, g.as_mut_ptr()) };
    g.truncate(m.max(0) as usize);
    g.push(unsafe { libc::getegid() });
    g
}

fn check_serial(cfg: &Config) -> Check {
    const NAME: &str = "serial device";
    let port = &cfg.servo.port;
    let backend = match cfg.servo.backend {
        ServoBackend::Serial => "servo.backend = \"serial\"",
        ServoBackend::Sim => "servo.backend = \"sim\" (the robot needs \"serial\")",
    };
    match std::fs::metadata(port) {
        Err(e) => Check::problem(
            NAME,
            format!("{}: {e} ({backend})", port.display()),
            "plug in the U2D2 (USB) and power the arm; `ls -l /dev/ttyUSB* /dev/serial/by-id/` shows \
             its name; set servo.port to it",
        ),
        Ok(md) => {
            let group = group_name(md.gid());
            if accessible(port) {
                Check::ok(
                    NAME,
                    format!(
                        "{} (group {group}) is readable and writable; {backend}",
                        port.display()
                    ),
                )
            } else {
                let member = my_groups().contains(&md.gid());
                Check::problem(
                    NAME,
                    format!(
                        "{} exists but this user cannot open it (mode {:o}, group {group}{})",
                        port.display(),
                        md.permissions().mode() & 0o777,
                        if member { ", already a member" } else { "" }
                    ),
                    format!(
                        "`sudo usermod -aG {group} $USER` and log in again (the service user \
                         ibvsd gets it from ibvsd.service's SupplementaryGroups=dialout)"
                    ),
                )
            }
        }
    }
}

fn check_latency(cfg: &Config, paths: &Paths) -> Check {
    const NAME: &str = "FTDI latency_timer";
    let fix = format!(
        "install the shipped udev rule: `sudo install -m644 {} /etc/udev/rules.d/ && sudo udevadm \
         control --reload && sudo udevadm trigger` (or once: `echo 1 | sudo tee {}/<tty>/latency_timer`)",
        paths.udev_rule,
        paths.usb_serial_sysfs.display()
    );
    let Ok(entries) = std::fs::read_dir(&paths.usb_serial_sysfs) else {
        return Check::skipped(
            NAME,
            format!(
                "no USB serial devices ({} absent)",
                paths.usb_serial_sysfs.display()
            ),
        );
    };
    // The tty the configured port resolves to (a by-id link names it too).
    let tty = std::fs::canonicalize(&cfg.servo.port)
        .ok()
        .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()));
    let mut found = Vec::new();
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let file = e.path().join("latency_timer");
        if let Ok(v) = std::fs::read_to_string(&file) {
            found.push((name, v.trim().parse::<u32>().ok()));
        }
    }
    if found.is_empty() {
        return Check::skipped(
            NAME,
            "no FTDI adapter (no usb-serial device with a latency_timer)",
        );
    }
    let relevant: Vec<&(String, Option<u32>)> = match &tty {
        Some(t) if found.iter().any(|(n, _)| n == t) => {
            found.iter().filter(|(n, _)| n == t).collect()
        }
        _ => found.iter().collect(),
    };
    let bad: Vec<String> = relevant
        .iter()
        .filter(|(_, v)| *v != Some(1))
        .map(|(n, v)| format!("{n} = {}", v.map_or("?".into(), |v| format!("{v} ms"))))
        .collect();
    if bad.is_empty() {
        Check::ok(
            NAME,
            format!(
                "1 ms on {}",
                relevant
                    .iter()
                    .map(|(n, _)| n.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        )
    } else {
        Check::problem(
            NAME,
            format!(
                "{} (1 ms wanted: at 16 ms every bus cycle misses its deadline)",
                bad.join(", ")
            ),
            fix,
        )
    }
}

/// Ping every joint and the gripper; report model, firmware, errors.
fn check_servos(cfg: &Config) -> Vec<Check> {
    let mut bus = match dynamixel2::Bus::open(&cfg.servo.port, cfg.servo.baud) {
        Ok(b) => b,
        Err(e) => {
            return vec![Check::problem(
                "servos",
                format!(
                    "cannot open {} at {} baud: {e}",
                    cfg.servo.port.display(),
                    cfg.servo.baud
                ),
                "close other programs using the port (a running ibvsd, the Dynamixel Wizard)",
            )];
        }
    };
    let mut ids: Vec<(u8, &str)> = cfg.servo.ids.iter().map(|&i| (i, "joint")).collect();
    ids.push((cfg.servo.gripper_id, "gripper"));
    let mut out = Vec::new();
    for (id, role) in ids {
        let name = format!("servo {id} ({role})");
        let p = match bus.ping(id) {
            Ok(p) => p.data,
            Err(e) => {
                out.push(Check::problem(
                    &name,
                    format!("no answer to ping at {} baud: {e}", cfg.servo.baud),
                    "check power (12 V), the cable chain and the id/baud with the Dynamixel Wizard \
                     (ids 11–15, 1 Mbps for the OMX)",
                ));
                continue;
            }
        };
        let hw = bus
            .read_u8(id, ct::HARDWARE_ERROR_STATUS)
            .map(|r| r.data)
            .unwrap_or(0);
        let mut problems = Vec::new();
        let mut fixes = Vec::new();
        if p.model != ct::MODEL_XM430_W350 {
            problems.push(format!(
                "model {} is not an XM430-W350 ({})",
                p.model,
                ct::MODEL_XM430_W350
            ));
            fixes.push("use XM430-W350-T servos (the control table is XM430's)".to_string());
        }
        if p.firmware < MIN_WATCHDOG_FIRMWARE {
            problems.push(format!(
                "firmware {} has no Bus Watchdog (needs ≥ {MIN_WATCHDOG_FIRMWARE}): a killed daemon would not stop the arm",
                p.firmware
            ));
            fixes
                .push("update the firmware with the Dynamixel Wizard 2.0 (Firmware Update)".into());
        }
        if hw != 0 {
            problems.push(format!(
                "hardware error {}",
                ct::describe_hardware_error(hw)
            ));
            fixes.push(
                "remove the cause (load, heat, voltage), then power-cycle or reboot the servo"
                    .into(),
            );
        }
        let detail = format!("model {}, firmware {}", p.model, p.firmware);
        out.push(if problems.is_empty() {
            Check::ok(&name, format!("{detail}, no hardware error"))
        } else {
            Check::problem(
                &name,
                format!("{detail}: {}", problems.join("; ")),
                fixes.join("; "),
            )
        });
    }
    out
}

fn check_video(cfg: &Config) -> Check {
    use v4l::video::Capture;
    const NAME: &str = "video device";
    let dev = &cfg.camera.device;
    let present: Vec<String> = std::fs::read_dir("/dev")
        .map(|d| {
            let mut v: Vec<String> = d
                .flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with("video"))
                .collect();
            v.sort();
            v
        })
        .unwrap_or_default();
    let source = if cfg.camera.source == CameraSource::V4l2 {
        ""
    } else {
        " (camera.source is not \"v4l2\"; the robot needs it)"
    };
    if !dev.exists() {
        return Check::problem(
            NAME,
            format!(
                "{} does not exist{source}; video devices here: {}",
                dev.display(),
                if present.is_empty() {
                    "none".into()
                } else {
                    present.join(", ")
                }
            ),
            "plug the ZED mini into a USB 3 port (blue) and check `ls /dev/video*`; set camera.device",
        );
    }
    if !accessible(dev) {
        return Check::problem(
            NAME,
            format!("{} exists but this user cannot open it", dev.display()),
            "`sudo usermod -aG video $USER` and log in again (ibvsd.service has SupplementaryGroups=video)",
        );
    }
    let device = match v4l::Device::with_path(dev) {
        Ok(d) => d,
        Err(e) => {
            return Check::problem(
                NAME,
                format!("{}: cannot open: {e}", dev.display()),
                "is another program using the camera?",
            );
        }
    };
    let caps = device
        .query_caps()
        .map(|c| format!("{} ({}, driver {})", c.card, c.bus, c.driver))
        .unwrap_or_else(|e| format!("capabilities unreadable: {e}"));
    let want = match cfg.camera.pixel_format {
        PixelFormat::Yuyv => *b"YUYV",
        PixelFormat::Mjpeg => *b"MJPG",
    };
    let formats = device.enum_formats().unwrap_or_default();
    let mut modes = Vec::new();
    let mut have_wanted = false;
    for f in &formats {
        let sizes = device.enum_framesizes(f.fourcc).unwrap_or_default();
        let list: Vec<String> = sizes
            .into_iter()
            .flat_map(|s| s.size.to_discrete())
            .map(|d| {
                if f.fourcc.repr == want
                    && d.width == cfg.camera.width
                    && d.height == cfg.camera.height
                {
                    have_wanted = true;
                }
                let sbs = if d.width == 2 * (d.height * 16 / 9) {
                    " (side-by-side)"
                } else {
                    ""
                };
                format!("{}x{}{sbs}", d.width, d.height)
            })
            .collect();
        modes.push(format!("{} [{}]", f.fourcc, list.join(" ")));
    }
    let detail = format!("{}: {caps}; formats: {}", dev.display(), modes.join("; "));
    if have_wanted {
        Check::ok(
            NAME,
            format!(
                "{detail}; configured {}x{} {} is offered",
                cfg.camera.width,
                cfg.camera.height,
                String::from_utf8_lossy(&want)
            ),
        )
    } else {
        Check::problem(
            NAME,
            format!(
                "{detail}; the configured {}x{} {} is not offered",
                cfg.camera.width,
                cfg.camera.height,
                String::from_utf8_lossy(&want)
            ),
            "set camera.width/height/pixel_format to an offered mode (ZED mini side-by-side: \
             2560x720 YUYV with crop = \"left-half\")",
        )
    }
}

fn rlimit(resource: libc::__rlimit_resource_t) -> Option<(u64, u64)> {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit fills the struct it is given.
    (unsafe { libc::getrlimit(resource, &mut r) } == 0).then_some((r.rlim_cur, r.rlim_max))
}

fn check_rt(cfg: &Config) -> Vec<Check> {
    let root = unsafe { libc::geteuid() } == 0;
    let mut out = Vec::new();
    let want = u64::from(cfg.control_loop.rt_priority);
    let name = "RLIMIT_RTPRIO";
    out.push(match rlimit(libc::RLIMIT_RTPRIO) {
        _ if want == 0 => Check::ok(name, "loop.rt_priority = 0: no real-time scheduling asked"),
        _ if root => Check::ok(name, format!("running as root: SCHED_FIFO {want} allowed")),
        Some((cur, _)) if cur >= want => Check::ok(name, format!("{cur} ≥ loop.rt_priority {want}")),
        Some((cur, max)) => Check::problem(
            name,
            format!("soft limit {cur} (hard {max}) < loop.rt_priority {want}: the loop would run without SCHED_FIFO"),
            "run as the service (ibvsd.service sets LimitRTPRIO=90), or add `@ibvsd - rtprio 90` to /etc/security/limits.d/ibvsd.conf",
        ),
        None => Check::problem(name, "getrlimit failed", "check the kernel"),
    });
    let name = "RLIMIT_MEMLOCK";
    out.push(match rlimit(libc::RLIMIT_MEMLOCK) {
        _ if !cfg.control_loop.mlockall => Check::ok(name, "loop.mlockall = false: not needed"),
        _ if root => Check::ok(name, "running as root: mlockall allowed"),
        Some((cur, _)) if cur == libc::RLIM_INFINITY => Check::ok(name, "unlimited"),
        Some((cur, max)) => Check::problem(
            name,
            format!("soft limit {} KiB (hard {max}) with loop.mlockall = true: mlockall(MCL_FUTURE) would fail or later allocations would", cur / 1024),
            "run as the service (LimitMEMLOCK=infinity in ibvsd.service) or `@ibvsd - memlock unlimited` in /etc/security/limits.d/",
        ),
        None => Check::problem(name, "getrlimit failed", "check the kernel"),
    });
    out
}

fn check_onnx(cfg: &Config) -> Check {
    use crate::detect::onnx::runtime;
    const NAME: &str = "ONNX Runtime";
    let needed = cfg.detector.kind == DetectorKind::Onnx;
    match runtime::resolve_library(cfg.detector.ort_library.as_deref()) {
        Ok((path, source)) => match runtime::library_version(&path) {
            Ok(v) if v.starts_with("1.31") => {
                Check::ok(NAME, format!("{v} at {} ({source:?})", path.display()))
            }
            Ok(v) => Check::problem(
                NAME,
                format!(
                    "{} reports version {v}; the daemon is built against 1.31",
                    path.display()
                ),
                "install onnxruntime==1.31.1 (pip) and point detector.ort_library or ORT_DYLIB_PATH at its capi/libonnxruntime.so.1.31.1",
            ),
            Err(e) => Check::problem(
                NAME,
                format!("{}: {e}", path.display()),
                "point detector.ort_library at libonnxruntime.so.1.31.1",
            ),
        },
        Err(e) if needed => Check::problem(
            NAME,
            format!("{e}"),
            "`python3 -m pip install onnxruntime==1.31.1` (scripts/setup does), or set detector.ort_library",
        ),
        Err(e) => Check::skipped(
            NAME,
            format!("detector.kind is not \"onnx\"; library not found: {e}"),
        ),
    }
}

/// The keypoint model: found by the daemon's lookup order (the configured
/// file, else the installed or the shipped one), and it loads (the load
/// checks the ONNX contract).
fn check_model(cfg: &Config) -> Check {
    use crate::detect::model_lookup;
    use crate::detect::onnx::{OnnxConfig, OnnxDetector};
    const NAME: &str = "keypoint model";
    if cfg.detector.kind != DetectorKind::Onnx {
        return Check::skipped(NAME, format!("detector.kind is {:?}", cfg.detector.kind));
    }
    let (model, source) = match model_lookup::resolve(cfg.detector.model.as_deref()) {
        Ok(found) => found,
        Err(e) => {
            let shipped = model_lookup::SHIPPED_MODEL;
            return Check::problem(
                NAME,
                e.to_string(),
                match &cfg.detector.model {
                    Some(p) => format!(
                        "install the model there (the shipped one: `install -Dm644 models/{shipped} {}`), or change detector.model",
                        p.display()
                    ),
                    None => format!(
                        "install the shipped model: `install -Dm644 models/{shipped} /usr/share/ibvsd/models/{shipped}`"
                    ),
                },
            );
        }
    };
    let loaded = OnnxDetector::load(&OnnxConfig {
        model: model.clone(),
        library: cfg.detector.ort_library.clone(),
        threads: 1,
        use_cuda: false,
    });
    match loaded {
        Ok(_) => Check::ok(NAME, format!("{} ({source}) loads", model.display())),
        Err(e) => Check::problem(
            NAME,
            format!("{} ({source}) does not load: {e}", model.display()),
            "re-export the model (python3 -m train export) or install the shipped one",
        ),
    }
}

fn check_iceoryx(paths: &Paths) -> Vec<Check> {
    let mut out = Vec::new();
    let name = "iceoryx2 /dev/shm";
    out.push(match std::fs::metadata(&paths.shm) {
        Ok(md) if md.is_dir() && accessible(&paths.shm) => {
            let mode = md.permissions().mode();
            if mode & 0o1000 == 0 && mode & 0o002 != 0 {
                Check::problem(
                    name,
                    format!(
                        "{} is world-writable without the sticky bit (mode {:o})",
                        paths.shm.display(),
                        mode & 0o7777
                    ),
                    "`sudo chmod 1777 /dev/shm`",
                )
            } else {
                Check::ok(
                    name,
                    format!(
                        "{} writable (mode {:o})",
                        paths.shm.display(),
                        mode & 0o7777
                    ),
                )
            }
        }
        Ok(_) => Check::problem(
            name,
            format!(
                "{} is not a writable folder for this user",
                paths.shm.display()
            ),
            "`sudo chmod 1777 /dev/shm` (a tmpfs)",
        ),
        Err(e) => Check::problem(
            name,
            format!("{}: {e}", paths.shm.display()),
            "mount a tmpfs on /dev/shm",
        ),
    });
    let name = "iceoryx2 service folder";
    let dir = &paths.iceoryx_dir;
    out.push(match std::fs::metadata(dir) {
        Ok(md) => {
            let me = unsafe { libc::geteuid() };
            if accessible(dir) {
                Check::ok(name, format!("{} exists, writable (owner uid {}); monitors must run as the same user as the daemon", dir.display(), md.uid()))
            } else {
                Check::problem(
                    name,
                    format!("{} belongs to uid {} and is not writable by uid {me}: the publisher cannot create its service", dir.display(), md.uid()),
                    "run the daemon and monitors as the service user (`sudo -u ibvsd ...`), or remove the stale folder after stopping every ibvsd process",
                )
            }
        }
        Err(_) => {
            let parent = dir.parent().unwrap_or(Path::new("/tmp"));
            if accessible(parent) {
                Check::ok(name, format!("{} absent; created on first run ({} writable)", dir.display(), parent.display()))
            } else {
                Check::problem(name, format!("{} absent and {} not writable", dir.display(), parent.display()), "make /tmp writable (mode 1777); the unit must not use PrivateTmp=yes")
            }
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_devices_are_problems_with_fixes() {
        let mut cfg = Config::default();
        cfg.servo.backend = ServoBackend::Serial;
        cfg.servo.port = PathBuf::from("/nonexistent/ttyUSB9");
        cfg.camera.device = PathBuf::from("/nonexistent/video9");
        let paths = Paths {
            usb_serial_sysfs: PathBuf::from("/nonexistent/sys"),
            ..Paths::default()
        };
        let checks = run_all(&cfg, &paths);
        let by = |n: &str| {
            checks
                .iter()
                .find(|c| c.name == n)
                .unwrap_or_else(|| panic!("{n}: {checks:?}"))
        };
        assert_eq!(by("serial device").status, Status::Problem);
        assert!(by("serial device").fix.is_some());
        assert_eq!(by("video device").status, Status::Problem);
        assert_eq!(by("servos").status, Status::Skipped);
        assert_eq!(by("FTDI latency_timer").status, Status::Skipped);
        for c in &checks {
            assert!(!c.render().is_empty());
        }
    }

    #[test]
    fn latency_timer_of_16_ms_is_a_problem_and_1_ms_is_fine() {
        let root = std::env::temp_dir().join(format!("ibvsd-doctor-sysfs-{}", std::process::id()));
        let dev = root.join("ttyUSB0");
        std::fs::create_dir_all(&dev).unwrap();
        std::fs::write(dev.join("latency_timer"), "16\n").unwrap();
        let paths = Paths {
            usb_serial_sysfs: root.clone(),
            ..Paths::default()
        };
        let cfg = Config::default();
        let c = check_latency(&cfg, &paths);
        assert_eq!(c.status, Status::Problem, "{c:?}");
        assert!(c.fix.as_deref().unwrap().contains("99-ibvsd-u2d2.rules"));
        std::fs::write(dev.join("latency_timer"), "1\n").unwrap();
        assert_eq!(check_latency(&cfg, &paths).status, Status::Ok);
        let _ = std::fs::remove_dir_all(&root);
    }
}
