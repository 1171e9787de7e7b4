//! Issue 5: the e-stop input and the enable output as `moca run` builds them
//! (`moca_runtime::run::app::open_safety_pins` -> `moca_runtime::safety_pins::safety_pins` -> `Core::new`), with
//! embedded-hal-mock pins in place of the Linux GPIO lines: pressing the e-stop stops the robot
//! on the tick the pin is read, and drops the enable output. And a configured line that cannot
//! be opened refuses to run, naming the field (this machine has no /dev/gpiochip*).

use embedded_hal_mock::eh1::digital::{Mock as PinMock, State as S, Transaction as T};
use moca_config::{Config, GpioLine, Level, Mode};
use moca_core::safety::FaultKind;
use moca_core::tick::{ArmState, Core, CoreEvent, TickInput};
use moca_runtime::safety_pins::safety_pins;
use protocol::lcm::moca::WholebodyStatus as W;

const Q_READY: [f64; 7] = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];

fn sim_config_with_gpio() -> Config {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/moca-sim.toml");
    let mut cfg = Config::load(&p).unwrap();
    cfg.safety.estop = Some(GpioLine {
        chip: "/dev/gpiochip-moca-test".into(),
        line: 17,
        active: Level::Low,
    });
    cfg.safety.enable = Some(GpioLine {
        chip: "/dev/gpiochip-moca-test".into(),
        line: 27,
        active: Level::High,
    });
    cfg
}

#[test]
fn estop_pressed_stops_on_the_same_tick_and_drops_enable() {
    let cfg = sim_config_with_gpio();
    // Normally closed, active low: high = released, low = pressed.
    let estop = PinMock::new(&[
        T::get(S::High), // start
        T::get(S::High), // tick 1
        T::get(S::High), // tick 2
        T::get(S::High), // tick 3
        T::get(S::Low),  // tick 4: pressed
    ]);
    let enable = PinMock::new(&[
        T::set(S::Low),  // Supervisor::new: disabled until started
        T::set(S::High), // start
        T::set(S::Low),  // tick 4: the e-stop drops it at once
    ]);
    let opened = std::cell::RefCell::new(Vec::new());
    let (estop, enable) = safety_pins(
        &cfg.safety,
        |l| {
            opened.borrow_mut().push(("estop", l.line));
            Ok::<_, String>(estop)
        },
        |l| {
            opened.borrow_mut().push(("enable", l.line));
            Ok::<_, String>(enable)
        },
    )
    .unwrap();
    assert_eq!(opened.into_inner(), [("estop", 17), ("enable", 27)]);
    assert!(estop.is_present() && enable.is_present());

    let model = cfg.load_model().unwrap();
    let mut cc = cfg.controller_config(moca_config::Mode::default());
    cc.initial_mode = Mode::Clm;
    let mut core = Core::new(&cfg.core_params(), model, cc, None, estop, enable, [0.0; 3]).unwrap();
    core.start(0).unwrap();
    let mut input = TickInput::new(cfg.base.node_ids.as_array());
    let mut stopped_at = None;
    for k in 1..=5u64 {
        input.arm = Some(ArmState {
            q: Q_READY,
            dq: [0.0; 7],
            tau_ext: [0.0; 7],
            accepts_torque: true,
            robot_mode: 2,
            utime: (k * 1000) as i64,
            robot_utime: (k * 1000) as i64,
        });
        let out = core.tick(&input, k * 1000);
        if k < 4 {
            assert!(out.arm_active, "tick {k}");
            assert!(!out.quick_stop, "tick {k}");
        } else {
            // The e-stop stops the arm under control: the stop torque answers every status.
            assert!(out.arm_active && out.quick_stop, "tick {k}");
            assert_eq!(out.telemetry.fault_flags, W::FAULT_ESTOP);
            assert_eq!(out.telemetry.run_state, W::RUN_FAULT);
            if k == 4 {
                let f = out.events.iter().find_map(|e| match e {
                    CoreEvent::Fault(f) => Some(*f),
                    _ => None,
                });
                let f = f.expect("the fault is announced on the tick it latched");
                assert_eq!(f.kind, FaultKind::EmergencyStop);
                assert!(f.to_string().contains("emergency stop pressed"), "{f}");
                stopped_at = Some(f.at_us);
            }
        }
    }
    // Pressed at tick 4 (4000 us): stopped at 4000 us, 0 ticks later.
    assert_eq!(stopped_at, Some(4000));
    println!("e-stop read at 4000 us, stop latched at {stopped_at:?} us");
    // Every expected pin transaction happened, and no other.
    let (e, o) = core.into_pins();
    let (mut e, mut o) = (e.into_inner().unwrap(), o.into_inner().unwrap());
    e.done();
    o.done();
}

/// No GPIO chip on this machine: `moca run`'s own opener refuses, naming the field and chip.
#[cfg(feature = "gpio")]
#[test]
fn a_configured_line_that_cannot_be_opened_refuses_to_run() {
    let cfg = sim_config_with_gpio();
    let Err(err) = moca_runtime::run::app::open_safety_pins(&cfg) else {
        panic!("opened /dev/gpiochip-moca-test");
    };
    assert_eq!(err.field, "safety.estop");
    assert!(err.reason.contains("/dev/gpiochip-moca-test"), "{err}");
    println!("{err}");
}

/// Without the `gpio` feature the configuration itself is refused (see config.rs), and the
/// opener refuses too: `cargo test -p bridge --no-default-features --test estop_gpio`.
#[cfg(not(feature = "gpio"))]
#[test]
fn without_gpio_a_configured_line_is_refused() {
    let cfg = sim_config_with_gpio();
    let errs = cfg.validate();
    assert!(
        errs.iter()
            .any(|e| e.path == "safety.estop" && e.reason.contains("without the `gpio` feature")),
        "{errs:?}"
    );
    let Err(err) = moca_runtime::run::app::open_safety_pins(&cfg) else {
        panic!("a build without gpio opened a line");
    };
    assert_eq!(err.field, "safety.estop");
}
