//! Device data never panics the host (STYLE §5.3): a "Crazyradio" that
//! answers every transfer with seeded random acks full of random CRTP-looking
//! packets, while the client runs its requests and streams.

use std::cell::RefCell;
use std::rc::Rc;
use std::time::Duration;

use futures::future::LocalBoxFuture;
use futures::{FutureExt, StreamExt};
use lhgeo_crazyflie_link::clock::timeout;
use lhgeo_crazyflie_link::connection::run_until;
use lhgeo_crazyflie_link::transport::DeviceInfo;
use lhgeo_crazyflie_link::{
    ClientOptions, Clock, Crazyflie, LinkOptions, SharedClock, TransportError, UsbTransport, VirtualClock,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

struct Garbage {
    rng: RefCell<ChaCha8Rng>,
    clock: SharedClock,
}

impl UsbTransport for Garbage {
    fn device_info(&self) -> DeviceInfo {
        DeviceInfo {
            vendor_id: 0x1915,
            product_id: 0x7777,
            bcd_device: 0x0053,
            product: "Crazyradio PA USB Dongle".into(),
            ..Default::default()
        }
    }
    fn control_out<'a>(
        &'a self,
        r: u8,
        _v: u16,
        _i: u16,
        _d: &'a [u8],
    ) -> LocalBoxFuture<'a, Result<(), TransportError>> {
        futures::future::ready(if r == 0x23 || r == 0x24 { Err(TransportError::Stall) } else { Ok(()) }).boxed_local()
    }
    fn control_in<'a>(
        &'a self,
        _r: u8,
        _v: u16,
        _i: u16,
        _l: u16,
    ) -> LocalBoxFuture<'a, Result<Vec<u8>, TransportError>> {
        futures::future::ready(Err(TransportError::Stall)).boxed_local()
    }
    fn bulk_out<'a>(&'a self, _e: u8, _d: &'a [u8]) -> LocalBoxFuture<'a, Result<(), TransportError>> {
        let s = self.clock.sleep(Duration::from_micros(400));
        async move {
            s.await;
            Ok(())
        }
        .boxed_local()
    }
    fn bulk_in<'a>(&'a self, _e: u8, _l: usize) -> LocalBoxFuture<'a, Result<Vec<u8>, TransportError>> {
        let mut rng = self.rng.borrow_mut();
        let mut v = Vec::new();
        match rng.random_range(0..10) {
            0 => {}                                                                  // empty transfer
            1 => v.push(0x00),                                                       // not acked
            2 => v.extend((0..rng.random_range(1..64)).map(|_| rng.random::<u8>())), // pure noise
            _ => {
                v.push(0x01 | rng.random_range(0..16u8) << 4);
                let port = [2u8, 4, 5, 6, 13, 15][rng.random_range(0..6)];
                v.push(port << 4 | rng.random_range(0..16u8));
                let n = rng.random_range(0..31);
                let first = [0x00u8, 0x01, 0x02, 0x03, 0x0A, 0x0B, 0x0C][rng.random_range(0..7)];
                v.extend((0..n).map(|i| if i == 0 { first } else { rng.random::<u8>() }));
            }
        }
        futures::future::ready(Ok(v)).boxed_local()
    }
    fn abort_pending(&self) -> LocalBoxFuture<'_, Result<(), TransportError>> {
        futures::future::ready(Ok(())).boxed_local()
    }
}

#[test]
fn random_acks_never_panic_the_link_or_the_client() {
    // Only seeds whose garbage is taken for a Crazyflie exercise the client (most are refused
    // while connecting): try seeds until eight have connected.
    let mut connected = Vec::new();
    for seed in 0..128u64 {
        if connected.len() == 8 {
            break;
        }
        let clock = VirtualClock::new();
        let t: Rc<dyn UsbTransport> =
            Rc::new(Garbage { rng: RefCell::new(ChaCha8Rng::seed_from_u64(seed)), clock: clock.shared() });
        let c = clock.clone();
        clock.run(async {
            let opts = ClientOptions { request_timeout: Duration::from_millis(20), attempts: 2, ..Default::default() };
            let Ok((cf, driver)) = Crazyflie::connect(
                &"radio://0/80/2M/E7E7E7E7E7".parse().unwrap(),
                t,
                c.shared(),
                LinkOptions::default(),
                opts,
            )
            .await
            else {
                return;
            };
            connected.push(seed);
            let _ = run_until(driver, async {
                let _ = cf.init().await;
                let _ = cf.firmware_version().await;
                let _ = cf.param_toc(&lhgeo_crazyflie_link::client::NoTocCache, &mut |_| {}).await;
                let _ = cf.memories().await;
                let _ = cf.read_geometries().await;
                let mut angles = cf.angle_stream();
                let mut groups = cf.matched_stream();
                let end = c.now() + Duration::from_millis(300);
                while c.now() < end {
                    let _ = timeout(&c, Duration::from_millis(10), angles.next()).await;
                    let _ = timeout(&c, Duration::from_millis(10), groups.next()).await;
                }
            })
            .await;
            let st = cf.link_stats();
            assert!(st.downlink_packets > 100, "seed {seed}: garbage reached the client: {st:?}");
        });
    }
    assert_eq!(connected.len(), 8, "seeds whose garbage reached the client: {connected:?}");
}
