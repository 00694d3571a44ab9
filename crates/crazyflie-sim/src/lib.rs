//! Layer: a simulated Crazyflie and Crazyradio behind the link's [`UsbTransport`], for native
//! tests, the app's "Simulated Crazyflie" connection and browser tests (a
//! fake `navigator.usb` backed by this code compiled to wasm). No threads, no
//! OS APIs: all time comes from the injected [`lhgeo_crazyflie_link::Clock`], all
//! randomness from seeded ChaCha RNGs. Pure: no web dependencies.
//!
//! It behaves as the firmware does (each rule cites the upstream file and function) and is
//! configurable as each firmware release ([`FirmwareRelease`]). Every byte it sends or
//! receives is built and parsed by `lhgeo-crazyflie-protocol`.
//!
//! A crate of its own because its room is the geometry crate's simulated scene: the link
//! needs no geometry, and only what simulates a Crazyflie in a room depends on both. The
//! room is perfect by default; [`RoomEffects::classroom`] makes it a real one (LH2 sweep
//! noise, lost rotations, occlusions, reflections, at most 4 stations received at once).
//!
//! # Example (virtual time)
//! ```
//! use lhgeo_crazyflie_link::connection::run_until;
//! use lhgeo_crazyflie_sim::{Sim, SimOptions};
//! use lhgeo_crazyflie_link::{client::NoTocCache, ClientOptions, Crazyflie, LinkOptions, VirtualClock};
//!
//! let clock = VirtualClock::new();
//! let sim = Sim::new(clock.shared(), SimOptions::default());
//! let c = clock.clone();
//! let geometries = clock.run(async move {
//!     let uri = "radio://0/80/2M/E7E7E7E7E7".parse().unwrap();
//!     let (cf, driver) = Crazyflie::connect(&uri, sim.radio_transport(), c.shared(), LinkOptions::default(), ClientOptions::default())
//!         .await?;
//!     // The driver runs the link; in the browser: `wasm_bindgen_futures::spawn_local`.
//!     run_until(driver, async {
//!         cf.init().await?;
//!         cf.param_toc(&NoTocCache, &mut |p| println!("TOC {}/{}", p.done, p.total)).await?;
//!         cf.read_geometries().await
//!     })
//!     .await?
//!     .map_err(Into::into)
//! });
//! let geometries: Result<_, lhgeo_crazyflie_link::ClientError> = geometries;
//! assert_eq!(geometries.unwrap().len(), 4);
//! ```

#![warn(missing_docs)]

pub mod crazyflie;
pub mod radio;
pub mod room;
pub mod usb;

use std::cell::RefCell;
use std::rc::Rc;

pub use crazyflie::{CrazyflieOptions, CrazyflieStats, DeckPath, FirmwareRelease, Scene, SimCrazyflie};
pub use radio::{LinkFaults, RadioPersonality, RadioStats, SimCrazyradio};
pub use room::RoomEffects;
pub use usb::SimCrazyflieUsb;

use lhgeo_crazyflie_link::clock::SharedClock;
use lhgeo_crazyflie_link::transport::UsbTransport;
use lhgeo_crazyflie_protocol::lighthouse::{BsCalibration, CalibSweep};
use lhgeo_geometry::{Calibration, CalibrationSweep};

/// Everything configurable about the simulation.
#[derive(Clone, Debug, PartialEq)]
pub struct SimOptions {
    /// Which Crazyradio.
    pub radio: RadioPersonality,
    /// Radio faults and timing.
    pub faults: LinkFaults,
    /// The Crazyflie and its scene.
    pub crazyflie: CrazyflieOptions,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions {
            radio: RadioPersonality::Radio2,
            faults: LinkFaults::default(),
            crazyflie: CrazyflieOptions::default(),
        }
    }
}

/// One simulated Crazyflie reachable through a simulated Crazyradio and through its USB port.
pub struct Sim {
    /// The dongle (also the radio transport).
    pub radio: SimCrazyradio,
    /// The Crazyflie's USB port (also a transport).
    pub usb: SimCrazyflieUsb,
    /// The Crazyflie model, for inspection and fault injection.
    pub crazyflie: Rc<RefCell<SimCrazyflie>>,
}

impl Sim {
    /// Build the simulation.
    pub fn new(clock: SharedClock, opts: SimOptions) -> Sim {
        let crazyflie = Rc::new(RefCell::new(SimCrazyflie::new(opts.crazyflie)));
        let radio = SimCrazyradio::new(clock.clone(), opts.radio, opts.faults, vec![crazyflie.clone()]);
        let usb = SimCrazyflieUsb::new(clock, crazyflie.clone());
        Sim { radio, usb, crazyflie }
    }
    /// Another simulated Crazyflie that the same dongle reaches (set `opts`' channel, data
    /// rate or address apart from the first one's); its model, for inspection. The
    /// [`Sim::usb`] port stays the first Crazyflie's.
    pub fn add_crazyflie(&self, opts: CrazyflieOptions) -> Rc<RefCell<SimCrazyflie>> {
        let cf = Rc::new(RefCell::new(SimCrazyflie::new(opts)));
        self.radio.add_crazyflie(cf.clone());
        cf
    }
    /// The Crazyradio as a transport.
    pub fn radio_transport(&self) -> Rc<dyn UsbTransport> {
        Rc::new(self.radio.clone())
    }
    /// The Crazyflie USB port as a transport.
    pub fn usb_transport(&self) -> Rc<dyn UsbTransport> {
        Rc::new(self.usb.clone())
    }
    /// Crazyflie counters.
    pub fn stats(&self) -> CrazyflieStats {
        self.crazyflie.borrow().stats
    }
}

/// The calibration record a base station of the simulated room sends over the air (valid,
/// in the firmware's f32): what the Crazyflie stores once it has decoded the station's OOTX.
pub fn calibration_record(c: &Calibration) -> BsCalibration {
    let sweep = |s: &CalibrationSweep| CalibSweep {
        phase: s.phase as f32,
        tilt: s.tilt as f32,
        curve: s.curve as f32,
        gibmag: s.gibmag as f32,
        gibphase: s.gibphase as f32,
        ogeemag: s.ogeemag as f32,
        ogeephase: s.ogeephase as f32,
    };
    BsCalibration { sweeps: [sweep(&c.sweeps[0]), sweep(&c.sweeps[1])], uid: c.uid, valid: true }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_calibration_record_carries_every_parameter_of_both_sweeps() {
        let mut c = Calibration { uid: 0xDEAD_BEEF, ..Default::default() };
        c.sweeps[1].ogeephase = 0.25;
        c.sweeps[0].tilt = -0.5;
        let r = calibration_record(&c);
        assert_eq!((r.uid, r.valid, r.sweeps[1].ogeephase, r.sweeps[0].tilt), (0xDEAD_BEEF, true, 0.25, -0.5));
        assert_eq!(BsCalibration::try_from(&r.to_bytes()[..]), Ok(r), "a record the codec reads back");
    }
}
