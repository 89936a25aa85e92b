//! `ibvsd doctor`: pre-flight checks of the robot machine (see
//! `ibvsd::bringup::doctor`). Exit 0 when nothing is a problem, 1 otherwise.

use std::path::PathBuf;

use clap::Args;
use ibvsd::bringup::doctor::{self, Check, Paths, Status};
use ibvsd::config::{CameraSource, Config, ServoBackend};

use crate::{Failure, Outcome};

#[derive(Debug, Args)]
pub struct DoctorArgs {
    /// Config file; default /etc/ibvsd/ibvsd.toml.
    #[arg(long)]
    config: Option<PathBuf>,
}

impl DoctorArgs {
    pub fn run(self) -> Outcome {
        let path = self
            .config
            .unwrap_or_else(|| PathBuf::from(crate::DEFAULT_CONFIG));
        let mut checks = Vec::new();
        let cfg = match Config::load(&path) {
            Ok(c) => {
                checks.push(Check {
                    name: "config".into(),
                    status: Status::Ok,
                    detail: format!("{} is valid", path.display()),
                    fix: None,
                });
                c
            }
            Err(e) => {
                checks.push(Check {
                    name: "config".into(),
                    status: Status::Problem,
                    detail: format!("{e}; checking with the robot defaults instead"),
                    fix: Some(format!(
                        "`sudo install -m640 -g ibvsd config/omx.toml {}` (or pass --config), then \
                         `ibvsd check-config` it",
                        path.display()
                    )),
                });
                let mut c = Config::default();
                c.servo.backend = ServoBackend::Serial;
                c.camera.source = CameraSource::V4l2;
                c
            }
        };
        checks.extend(doctor::run_all(&cfg, &Paths::default()));
        for c in &checks {
            println!("{}", c.render());
        }
        let count = |s: Status| checks.iter().filter(|c| c.status == s).count();
        let problems = count(Status::Problem);
        println!(
            "{} ok, {problems} problem(s), {} not applicable",
            count(Status::Ok),
            count(Status::Skipped)
        );
        if problems == 0 {
            Ok(())
        } else {
            Err(Failure::Refused)
        }
    }
}
