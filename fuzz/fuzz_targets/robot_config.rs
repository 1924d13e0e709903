//! Robot config parsing: TOML text -> checked `RobotConfig` (as if it were `config/robot.toml`,
//! so the URDF it names resolves next to it). Parsing must never panic, and a config that passes
//! the checks must build every part `vca-rt` builds from it (kinematics, supervision, task
//! space, limiter, executor, bus axes, master settings) without a panic, and its executor and
//! limiter must run a few ticks holding the home pose inside the limits.
#![no_main]

use libfuzzer_sys::fuzz_target;
use vca_fuzz::config_dir;
use vca_robot::config::RobotConfig;
use vca_robot::kinematics::ArmKinematics;
use vca_rt_core::assemble;
use vca_rt_core::capacity::MAX_AXES;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(cfg) = RobotConfig::parse(text, &config_dir().join("robot.toml")) else {
        return;
    };
    let _ = (cfg.substeps(), cfg.action_dim());
    for bus in &cfg.buses {
        let _ = cfg.bus_load(&bus.name);
        let _ = assemble::bus_axes(&cfg, &bus.name);
    }
    let _ = assemble::master_config(&cfg);
    let Ok(kinematics) = cfg
        .arms
        .iter()
        .map(|a| ArmKinematics::from_config(&cfg, a))
        .collect::<Result<Vec<_>, _>>()
    else {
        return;
    };
    let axes: usize = cfg.arms.iter().map(|a| a.joint.len() + 1).sum();
    if axes > MAX_AXES {
        // vca-rt refuses it with an error at this point.
        return;
    }
    let Ok(_supervision) = assemble::supervision(&cfg, &kinematics) else {
        return;
    };
    let Ok(task_space) = assemble::task_space(&cfg, &kinematics) else {
        return;
    };
    let home: Vec<f64> = cfg
        .arms
        .iter()
        .flat_map(|a| a.home.iter().copied())
        .collect();
    let initial = assemble::initial_command(task_space.as_ref(), &home);
    let mut executor = assemble::executor(&cfg, &initial);
    let Ok(mut limiter) = assemble::limiter(&cfg) else {
        return;
    };
    let dt = 1.0 / f64::from(cfg.rates.servo_hz);
    let mut command = [0.0; MAX_AXES];
    command[..home.len()].copy_from_slice(&home);
    let velocity = [0.0; MAX_AXES];
    for tick in 0..10 {
        assert!(executor.target(tick).is_none(), "no chunk, no target");
        let next = limiter.enforce(&command, &velocity, &command, dt);
        for (j, (x, l)) in next.iter().zip(limiter.limits()).enumerate() {
            assert!(x.is_finite() && *x >= l.min.min(command[j]) && *x <= l.max.max(command[j]));
        }
        command = next;
    }
});
