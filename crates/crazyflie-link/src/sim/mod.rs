//! A simulated Crazyflie and Crazyradio behind [`UsbTransport`], for native
//! tests, the app's "Simulated Crazyflie" connection and browser tests (a
//! fake `navigator.usb` backed by this code compiled to wasm). No threads, no
//! OS APIs: all time comes from the injected [`crate::Clock`], all randomness
//! from seeded ChaCha RNGs.
//!
//! ```text
//! let clock = VirtualClock::new();
//! let sim = Sim::new(clock.shared(), SimOptions::default());
//! let transport = sim.radio_transport();        // or sim.usb_transport()
//! // … connection::open(&"radio://0/80/2M/E7E7E7E7E7".parse()?, transport, clock.shared(), …)
//! ```

pub mod crazyflie;
pub mod radio;
pub mod usb;

use std::cell::RefCell;
use std::rc::Rc;

pub use crazyflie::{CrazyflieOptions, CrazyflieStats, DeckPath, FirmwareRelease, Scene, SimCrazyflie};
pub use radio::{LinkFaults, RadioPersonality, RadioStats, SimCrazyradio};
pub use usb::SimCrazyflieUsb;

use crate::clock::SharedClock;
use crate::transport::UsbTransport;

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
