//! The app's radio layer (issue 5, layer 3 and the app side of layers 4–5):
//!
//! * [`crate::usb`] — WebUSB [`lhgeo_crazyflie_link::UsbTransport`] (the only
//!   place JS errors are mapped);
//! * [`clock`] — the browser [`lhgeo_crazyflie_link::Clock`] (`performance.now()`,
//!   `setTimeout`) and a paced variant for the in-page simulator;
//! * [`toc_cache`] — a `TocCache` over localStorage;
//! * [`session`] — connection glue: opens the link, runs its driver with
//!   `spawn_local`, TOC, records, angle stream, write + verify + persist;
//! * [`panel`] — the connection panel's local reducer;
//! * [`sim_backend`] — the simulator as a synchronous USB device for the fake
//!   `navigator.usb` of the browser tests (exported by the app bin).

pub mod clock;
pub mod panel;
pub mod session;
pub mod sim_backend;
pub mod toc_cache;

use std::collections::BTreeMap;

use lhgeo_crazyflie_link::proto::{geometry_from_pose, pose_from_geometry, GeometryRecord};
use lhgeo_geometry::Pose;

/// Name of the page global that supplies a geometry to write when the app
/// passes none (`solved_geometry` is `None`): a test and demo hook.
pub const TEST_GEOMETRY_GLOBAL: &str = "__lhgeoTestGeometry";

#[derive(serde::Serialize, serde::Deserialize)]
struct GeoJson {
    origin: [f32; 3],
    rotation: [[f32; 3]; 3],
}

/// `{"<slot>": {"origin": [x, y, z], "rotation": [[r00, r01, r02], ..]}}`
/// (`world_from_bs`, rotation rows) for the poses.
pub fn geometry_json(poses: impl Iterator<Item = (u8, Pose)>) -> String {
    let m: BTreeMap<String, GeoJson> = poses
        .map(|(k, p)| {
            let g = geometry_from_pose(&p);
            (k.to_string(), GeoJson { origin: g.origin, rotation: g.rotation })
        })
        .collect();
    serde_json::to_string(&m).unwrap_or_default()
}

/// Parse [`geometry_json`]; `None` if malformed.
pub fn parse_geometry_json(s: &str) -> Option<BTreeMap<u8, Pose>> {
    let m: BTreeMap<String, GeoJson> = serde_json::from_str(s).ok()?;
    m.into_iter()
        .map(|(k, g)| {
            let rec = GeometryRecord { origin: g.origin, rotation: g.rotation, valid: true };
            Some((k.parse().ok()?, pose_from_geometry(&rec)))
        })
        .collect()
}

/// The geometry in [`TEST_GEOMETRY_GLOBAL`], if the page set one.
pub fn test_geometry() -> Option<BTreeMap<u8, Pose>> {
    let w = web_sys::window()?;
    let v = js_sys::Reflect::get(&w, &wasm_bindgen::JsValue::from_str(TEST_GEOMETRY_GLOBAL)).ok()?;
    parse_geometry_json(&v.as_string()?)
}
