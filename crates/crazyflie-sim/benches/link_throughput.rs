//! Packet rate the link sustains, against the simulator.
//!
//! `cargo bench -p lhgeo-crazyflie-sim --bench link_throughput`
//!
//! Two numbers per scenario:
//! * **virtual rate**: downlink CRTP packets per simulated second — what the
//!   poll loop achieves given the USB transfer time (the radio is strictly
//!   one OUT + one IN per transaction), i.e. the link's capacity;
//! * **wall rate**: packets the whole stack (simulator + link + client
//!   decode) processes per real second on this machine — the CPU headroom.

use std::time::{Duration, Instant};

use futures::StreamExt;
use lhgeo_crazyflie_link::connection::{self, run_until};
use lhgeo_crazyflie_link::{ClientOptions, Clock, Crazyflie, LinkOptions, VirtualClock};
use lhgeo_crazyflie_sim::{CrazyflieOptions, LinkFaults, Scene, Sim, SimOptions};

struct Outcome {
    received: u64,
    virtual_s: f64,
    wall_s: f64,
    dropped: u64,
    transactions: u64,
}

fn run(bs: u8, rate_hz: f64, transfer: Duration, loss: f64, secs: u64) -> Outcome {
    let clock = VirtualClock::new();
    let sim = Sim::new(
        clock.shared(),
        SimOptions {
            faults: LinkFaults {
                uplink_loss: loss,
                ack_loss: loss,
                transfer_time: transfer,
                seed: 3,
                ..Default::default()
            },
            crazyflie: CrazyflieOptions {
                slots: bs.max(2),
                scene: Scene::ring(bs),
                stream_rate_hz: rate_hz,
                ..Default::default()
            },
            ..Default::default()
        },
    );
    let c = clock.clone();
    let wall = Instant::now();
    let (received, virtual_s, transactions) = clock.run(async {
        let uri = "radio://0/80/2M/E7E7E7E7E7".parse().unwrap();
        let parts = connection::open(&uri, sim.radio_transport(), c.shared(), LinkOptions::default()).await.unwrap();
        let (cf, driver) = Crazyflie::new(parts, c.shared(), ClientOptions::default());
        run_until(driver, async {
            let mut stream = cf.angle_stream();
            cf.set_angle_stream(true).await.unwrap();
            let t0 = c.now();
            let tx0 = cf.link_stats().transactions;
            let mut n = 0u64;
            while c.now() - t0 < Duration::from_secs(secs) {
                stream.next().await.unwrap();
                n += 1;
            }
            (n, (c.now() - t0).as_secs_f64(), cf.link_stats().transactions - tx0)
        })
        .await
        .unwrap()
    });
    Outcome {
        received,
        virtual_s,
        wall_s: wall.elapsed().as_secs_f64(),
        dropped: sim.stats().downlink_dropped,
        transactions,
    }
}

/// Virtual seconds to download a `n`-item param TOC with `window` requests in flight.
fn toc_time(n: usize, window: usize, transfer: Duration, loss: f64) -> f64 {
    let clock = VirtualClock::new();
    let sim = Sim::new(
        clock.shared(),
        SimOptions {
            faults: LinkFaults {
                uplink_loss: loss,
                ack_loss: loss,
                transfer_time: transfer,
                seed: 5,
                ..Default::default()
            },
            crazyflie: CrazyflieOptions { filler_params: n.saturating_sub(10), ..Default::default() },
            ..Default::default()
        },
    );
    let c = clock.clone();
    clock.run(async {
        let uri = "radio://0/80/2M/E7E7E7E7E7".parse().unwrap();
        let parts = connection::open(&uri, sim.radio_transport(), c.shared(), LinkOptions::default()).await.unwrap();
        let (cf, driver) =
            Crazyflie::new(parts, c.shared(), ClientOptions { toc_window: window, ..Default::default() });
        run_until(driver, async {
            let t0 = c.now();
            cf.param_toc(&lhgeo_crazyflie_link::client::NoTocCache, &mut |_| {}).await.unwrap();
            (c.now() - t0).as_secs_f64()
        })
        .await
        .unwrap()
    })
}

fn main() {
    // `cargo bench` passes `--bench`; ignore arguments.
    println!(
        "{:<44} {:>9} {:>10} {:>9} {:>11} {:>12}",
        "scenario", "packets", "virt pkt/s", "dropped", "tx/s (virt)", "wall pkt/s"
    );
    let cases: &[(&str, u8, f64, u64, f64)] = &[
        ("16 BS x 50 Hz, 400 us/transfer (native-like)", 16, 50.0, 400, 0.0),
        ("16 BS x 50 Hz, 1 ms/transfer (slow browser)", 16, 50.0, 1000, 0.0),
        ("16 BS x 50 Hz, 400 us, 30 % loss both ways", 16, 50.0, 400, 0.3),
        ("saturated (16 x 500 Hz), 125 us/transfer", 16, 500.0, 125, 0.0),
        ("saturated (16 x 500 Hz), 400 us/transfer", 16, 500.0, 400, 0.0),
        ("saturated (16 x 500 Hz), 1 ms/transfer", 16, 500.0, 1000, 0.0),
        ("saturated (16 x 500 Hz), 400 us, 30 % loss", 16, 500.0, 400, 0.3),
    ];
    for &(name, bs, rate, us, loss) in cases {
        let o = run(bs, rate, Duration::from_micros(us), loss, 10);
        println!(
            "{:<44} {:>9} {:>10.0} {:>9} {:>11.0} {:>12.0}",
            name,
            o.received,
            o.received as f64 / o.virtual_s,
            o.dropped,
            o.transactions as f64 / o.virtual_s,
            o.received as f64 / o.wall_s
        );
    }
    println!();
    println!("{:<44} {:>10} {:>10}", "uncached 300-item param TOC (virtual s)", "window 1", "window 4");
    for (name, us, loss) in
        [("400 us/transfer", 400, 0.0), ("1 ms/transfer", 1000, 0.0), ("400 us/transfer, 30 % loss", 400, 0.3)]
    {
        let t = Duration::from_micros(us);
        println!("{:<44} {:>10.3} {:>10.3}", name, toc_time(300, 1, t, loss), toc_time(300, 4, t, loss));
    }
}
