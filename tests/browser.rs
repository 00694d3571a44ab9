//! Browser-only code in real headless Chromium (wasm-bindgen-test, main thread).
#![cfg(target_arch = "wasm32")]

use lhgeo_app::usb::map_js_error;
use lhgeo_crazyflie_link::TransportError;
use wasm_bindgen::JsValue;
use wasm_bindgen_test::*;

wasm_bindgen_test_configure!(run_in_browser);

fn dom_exception(message: &str, name: &str) -> JsValue {
    web_sys::DomException::new_with_message_and_name(message, name).expect("DOMException").into()
}

#[wasm_bindgen_test]
fn webusb_is_present_on_a_secure_page() {
    let nav = web_sys::window().expect("window").navigator();
    assert!(js_sys::Reflect::has(&nav, &JsValue::from_str("usb")).expect("reflect"));
}

#[wasm_bindgen_test]
fn dom_exceptions_map_to_typed_usb_errors() {
    assert_eq!(map_js_error(&dom_exception("No device selected.", "NotFoundError")), TransportError::NotFound);
    assert_eq!(
        map_js_error(&dom_exception("The device was disconnected.", "NotFoundError")),
        TransportError::Disconnected
    );
    assert_eq!(map_js_error(&dom_exception("Access denied.", "SecurityError")), TransportError::PermissionDenied);
    assert_eq!(
        map_js_error(&dom_exception("A transfer error has occurred.", "NetworkError")),
        TransportError::Disconnected
    );
    assert_eq!(
        map_js_error(&dom_exception("boom", "InvalidStateError")),
        TransportError::Other { name: "InvalidStateError".into(), message: "boom".into() }
    );
    // Not an exception at all: still a typed error, never a panic.
    assert!(matches!(map_js_error(&JsValue::from_f64(3.0)), TransportError::Other { .. }));
}

#[wasm_bindgen_test]
fn an_abort_is_the_link_layers_abort_and_permission_problems_explain_udev_and_winusb() {
    let aborted = map_js_error(&dom_exception("The transfer was cancelled.", "AbortError"));
    assert_eq!(aborted, TransportError::Aborted);
    let advice = lhgeo_app::usb_error::advice(&TransportError::PermissionDenied).expect("advice");
    assert!(advice.contains("udev") && advice.contains("WinUSB"), "{advice}");
}

#[wasm_bindgen_test]
async fn browser_clock_sleeps_at_least_the_requested_time() {
    use lhgeo_crazyflie_link::Clock;
    use std::time::Duration;
    let clock = lhgeo_app::radio::clock::BrowserClock::new();
    let t0 = clock.now();
    clock.sleep(Duration::from_millis(20)).await;
    let dt = clock.now() - t0;
    assert!(dt >= Duration::from_millis(19), "{dt:?}");
    // Racing a transfer with the clock: the timer wins over a never-ending future.
    let r =
        lhgeo_crazyflie_link::clock::timeout(&clock, Duration::from_millis(5), futures::future::pending::<()>()).await;
    assert_eq!(r, None);
}

#[wasm_bindgen_test]
fn toc_cache_round_trips_through_local_storage() {
    use lhgeo_crazyflie_link::client::{TocCache, TocKey, TocKind};
    let cache = lhgeo_app::radio::toc_cache::LocalStorageTocCache::new();
    let key = TocKey { kind: TocKind::Param, crc: 0xDEAD_BEEF };
    cache.put(&key, &[1, 2, 0xFF, 0]);
    assert_eq!(cache.get(&key), Some(vec![1, 2, 0xFF, 0]));
    let other = TocKey { kind: TocKind::Log, crc: 0xDEAD_BEEF };
    assert_eq!(cache.get(&other), None);
}

// The simulated USB device is test-only code (the `e2e` feature, which
// scripts/test enables for this suite).
#[cfg(feature = "e2e")]
#[wasm_bindgen_test]
fn simulated_usb_device_answers_the_crazyradio_open_sequence_synchronously() {
    use lhgeo_app::testing::sim_backend::{ControlStatus, SimDeviceKind, SimUsbDevice};
    use std::time::Duration;
    let dev = SimUsbDevice::new(SimDeviceKind::RadioPa, Box::new(|| Duration::ZERO));
    assert_eq!(dev.info().bcd_device, 0x0053);
    // The PA has no radio mode: STALL, like the real dongle.
    assert_eq!(dev.control_out(0x24, 0, 0, &[]), ControlStatus::Stall);
    assert_eq!(dev.control_out(0x01, 80, 0, &[]), ControlStatus::Ok);
    assert_eq!(dev.bulk_in(1, 64), None, "nothing to read before a packet");
    dev.bulk_out(1, &[0xFF]);
    let ack = dev.bulk_in(1, 64).expect("ack");
    assert_eq!(ack[0] & 1, 1, "the simulated Crazyflie acks a null packet: {ack:?}");
    let geo = lhgeo_formats::parse_system_config(&dev.true_geometry_yaml(None)).expect("a system config");
    assert_eq!(geo.geometries.len(), 2);
}

/// A file's bytes cross the worker boundary as one `Uint8Array` (a copy
/// the structured clone makes at memory speed), not as an array of numbers
/// built one call per byte, which stalled the page for tens of ms when the
/// demo was sent; and they read back equal.
#[wasm_bindgen_test]
fn file_bytes_cross_the_worker_boundary_as_one_typed_array() {
    use gloo_worker::Codec;
    use lhgeo_app::messages::{RawFile, SolverRequest};
    use lhgeo_app::worker::WorkerCodec;
    use wasm_bindgen::JsCast;
    let bytes: Vec<u8> = (0..=255u8).cycle().take(10_000).collect();
    let requests = [
        SolverRequest::OpenFile { job: 1, file_name: "a.yaml".into(), bytes: bytes.clone() },
        SolverRequest::ReadGeometry { job: 2, file_name: "b.yaml".into(), bytes: bytes.clone() },
        SolverRequest::OpenRaw {
            job: 3,
            name: "hall".into(),
            files: vec![RawFile {
                name: "1_Origin-rots.txt".into(),
                role: lhgeo_geometry::SampleRole::Origin,
                bytes: bytes.clone(),
            }],
            calib_name: "calibs.yaml".into(),
            calib: bytes.clone(),
        },
    ];
    for request in requests {
        let encoded = WorkerCodec::encode(&request);
        // externally tagged: { Variant: { …fields } }
        let variant = js_sys::Object::values(encoded.unchecked_ref()).get(0);
        let field = |name: &str| js_sys::Reflect::get(&variant, &name.into()).unwrap();
        let typed = match &request {
            SolverRequest::OpenRaw { .. } => {
                let file = js_sys::Array::from(&field("files")).get(0);
                vec![field("calib"), js_sys::Reflect::get(&file, &"bytes".into()).unwrap()]
            }
            _ => vec![field("bytes")],
        };
        for t in typed {
            let array = t.dyn_into::<js_sys::Uint8Array>().expect("the bytes are one Uint8Array");
            assert_eq!(array.to_vec(), bytes);
        }
        let back: SolverRequest = WorkerCodec::decode(encoded);
        assert_eq!(back, request);
    }
}

/// A result with the core's tagged enums (termination, weaknesses) crosses
/// the worker boundary and reads back equal; bincode could not read them.
#[wasm_bindgen_test]
fn worker_messages_round_trip_through_the_codec() {
    use gloo_worker::Codec;
    use lhgeo_app::messages::{BsRow, JobResult, Outcome, SolverEvent, StationNote, WorkerInfo};
    use lhgeo_app::worker::WorkerCodec;
    use lhgeo_geometry::diagnostics::Weakness;
    use lhgeo_geometry::refine::{ConvergenceCriterion, Termination};
    let outcome = Outcome::Solved {
        termination: Some(
            (&Termination::Converged {
                criterion: ConvergenceCriterion::FunctionTolerance { relative_decrease: 1e-9, threshold: 1e-8 },
            })
                .into(),
        ),
    };
    let result = JobResult {
        sample_ids: vec![3, 1, 4],
        samples_used: 3,
        base_stations: vec![BsRow {
            id: 2,
            samples: 3,
            links: 1,
            position_m: Some([1.0, -2.0, 2.5]),
            residual_rms_rad: Some(f64::NAN),
            position_sigma_m: None,
            facing: None,
            notes: vec![StationNote::Weak {
                weakness: Weakness::LargePositionSigma { sigma_m: 0.05, max_m: 0.02 },
                major_axis_to_line_of_sight_rad: Some(0.3),
            }],
            uncertainty: None,
        }],
        world_from_bs: [(2u8, lhgeo_geometry::Pose::identity())].into_iter().collect(),
        crossing_beam_m: Some((0.001, 0.002)),
        ..JobResult::empty("live capture", outcome)
    };
    let event = SolverEvent::Done {
        job: 7,
        result: Box::new(result),
        worker: WorkerInfo { in_worker: true, elapsed_ms: 3.0, warm_start: true },
    };
    let back: SolverEvent = WorkerCodec::decode(WorkerCodec::encode(&event));
    let SolverEvent::Done { result, .. } = &back else { panic!("{back:?}") };
    assert!(result.base_stations[0].residual_rms_rad.is_some_and(f64::is_nan), "NaN survives");
    let mut expected = event.clone();
    let mut got = back.clone();
    for e in [&mut expected, &mut got] {
        if let SolverEvent::Done { result, .. } = e {
            result.base_stations[0].residual_rms_rad = None;
        }
    }
    assert_eq!(got, expected);
}
