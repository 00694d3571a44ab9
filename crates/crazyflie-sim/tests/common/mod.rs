//! Set-up shared by the tests that run the client against the simulator. Each test binary
//! uses a part of it.
#![allow(dead_code)]

use futures::future::{select, Either, LocalBoxFuture};
use lhgeo_crazyflie_link::client::MatchedSample;
use lhgeo_crazyflie_link::connection;
use lhgeo_crazyflie_link::proto::GeometryRecord;
use lhgeo_crazyflie_link::{ClientOptions, Crazyflie, LinkError, LinkOptions, LinkUri, VirtualClock};
use lhgeo_crazyflie_sim::Sim;
use lhgeo_formats::grouping::{group_matched, AnglePacket, GroupingOptions, MatchedGroup};
use lhgeo_geometry::{Sample, SampleRole};

/// The simulated Crazyflie's default address, channel and rate.
pub const URI: &str = "radio://0/80/2M/E7E7E7E7E7";

/// A valid geometry: a station 2.5 m up at `(x, −2)`, looking along +y.
pub fn geometry(x: f32) -> GeometryRecord {
    GeometryRecord {
        origin: [x, -2.0, 2.5],
        rotation: [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
        valid: true,
    }
}

/// Open [`URI`] on the simulated Crazyradio with default options: the client and the
/// driver future that runs the link.
pub async fn connect(
    sim: &Sim,
    clock: &VirtualClock,
) -> Result<(Crazyflie, LocalBoxFuture<'static, LinkError>), LinkError> {
    connect_uri(sim, clock, &URI.parse().unwrap()).await
}

/// Open `uri` on the simulated Crazyradio with default options.
pub async fn connect_uri(
    sim: &Sim,
    clock: &VirtualClock,
    uri: &LinkUri,
) -> Result<(Crazyflie, LocalBoxFuture<'static, LinkError>), LinkError> {
    let parts = connection::open(uri, sim.radio_transport(), clock.shared(), LinkOptions::default()).await?;
    Ok(Crazyflie::new(parts, clock.shared(), ClientOptions::default()))
}

/// Run `body` while driving the link, and to its end even when the link ends first (as the
/// page runs its driver on its own), so the body's error is the one seen.
pub async fn run_to_end<T>(
    driver: LocalBoxFuture<'static, LinkError>,
    body: impl std::future::Future<Output = T>,
) -> T {
    futures::pin_mut!(body);
    match select(driver, body).await {
        Either::Left((_, body)) => body.await,
        Either::Right((v, _)) => v,
    }
}

/// Matched-stream packets grouped into samples as the page and the CLI group them (the one
/// grouping, `group_matched`), with its default of at least 2 stations per sample.
pub fn matched_samples(packets: &[MatchedSample]) -> Vec<Sample> {
    let packets: Vec<AnglePacket> = packets
        .iter()
        .map(|m| {
            let group = MatchedGroup { id: m.packet.group_id, count: m.packet.bs_count };
            let p = &m.packet.angles;
            AnglePacket::from_sensor_angles(m.time.as_secs_f64(), p.base_station, p.sensor_angles(), Some(group))
        })
        .collect();
    group_matched(&packets, SampleRole::Space, &GroupingOptions::default())
}
