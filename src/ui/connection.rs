//! The connection panel: connect over a Crazyradio, the USB cable or the
//! in-page simulator; TOC progress; angle stream with per-base-station rates
//! and status; geometry/calibration table; write + verify + persist the
//! solved geometry; disconnect. Keeps its own state (a local reducer over
//! [`PanelState`]); all I/O runs in `spawn_local` tasks, so nothing blocks.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::rc::Rc;

use lhgeo_geometry::Pose;
use wasm_bindgen_futures::spawn_local;
use web_sys::{HtmlInputElement, UsbDevice};
use yew::prelude::*;

use crate::radio::panel::{LinkChoice, PanelAction, PanelState, Phase, StreamState, WriteState};
use crate::radio::session::{self, PanelError, Report, Session};

/// Props: the solved geometry to write (`world_from_bs` by slot), if any.
#[derive(Properties, PartialEq, Clone)]
pub struct ConnectionPanelProps {
    /// From the solver; `None` until a session is solved.
    #[prop_or_default]
    pub solved_geometry: Option<BTreeMap<u8, Pose>>,
}

#[derive(Default, PartialEq)]
struct Store(PanelState);

impl Reducible for Store {
    type Action = PanelAction;
    fn reduce(self: Rc<Self>, action: PanelAction) -> Rc<Self> {
        Rc::new(Store(self.0.clone().reduce(action)))
    }
}

type Slot = Rc<RefCell<Option<Rc<Session>>>>;

fn choice_of(kind: crate::usb::DeviceKind) -> LinkChoice {
    match kind {
        crate::usb::DeviceKind::Crazyradio => LinkChoice::Radio,
        crate::usb::DeviceKind::CrazyflieUsb => LinkChoice::Usb,
    }
}

fn mask_slots(mask: u16) -> String {
    (0..16).filter(|i| mask & (1 << i) != 0).map(|i| i.to_string()).collect::<Vec<_>>().join(", ")
}

/// The panel.
#[function_component(ConnectionPanel)]
pub fn connection_panel(p: &ConnectionPanelProps) -> Html {
    let store = use_reducer(Store::default);
    let slot: Slot = use_mut_ref(|| None);
    let report: Report = {
        let d = store.dispatcher();
        Rc::new(move |a| d.dispatch(a))
    };
    let st = &store.0;
    // A device granted earlier, to reconnect without the chooser.
    let known: UseStateHandle<Option<(LinkChoice, UsbDevice)>> = use_state(|| None);
    {
        let known = known.clone();
        use_effect_with((), move |_| {
            let k = known.clone();
            spawn_local(async move {
                if let Ok(devices) = crate::usb::granted_devices().await {
                    if let Some((kind, d)) = devices.into_iter().next() {
                        k.set(Some((choice_of(kind), d)));
                    }
                }
            });
            // Plugging a granted device in offers Reconnect; unplugging withdraws it.
            let guard = crate::usb::watch_hotplug(Rc::new(move |plugged, kind, d| {
                known.set(plugged.then(|| (choice_of(kind), d)));
            }));
            move || drop(guard)
        });
    }

    let start = {
        let (report, slot, uri, known) = (report.clone(), slot.clone(), st.uri.clone(), known.clone());
        move |choice: LinkChoice, device: Option<UsbDevice>| {
            report(PanelAction::Connecting(choice));
            let (report, slot, uri, known) = (report.clone(), slot.clone(), uri.clone(), known.clone());
            // session::connect awaits requestDevice first (user activation).
            spawn_local(async move {
                let store_slot = slot.clone();
                let r = session::connect(choice, uri, device, report.clone(), move |s| {
                    if let Some(d) = s.usb_device() {
                        known.set(Some((choice, d)));
                    }
                    *store_slot.borrow_mut() = Some(s)
                })
                .await;
                if let Err(e) = r {
                    report(PanelAction::Failed(e));
                }
            });
        }
    };
    let connect = |choice: LinkChoice| {
        let start = start.clone();
        Callback::from(move |_: MouseEvent| start(choice, None))
    };
    let on_reconnect = {
        let (start, known) = (start.clone(), (*known).clone());
        Callback::from(move |_: MouseEvent| {
            if let Some((choice, d)) = known.clone() {
                start(choice, Some(d));
            }
        })
    };
    let on_uri = {
        let report = report.clone();
        Callback::from(move |e: InputEvent| {
            let input: HtmlInputElement = e.target_unchecked_into();
            report(PanelAction::SetUri(input.value()));
        })
    };
    let on_disconnect = {
        let (report, slot) = (report.clone(), slot.clone());
        Callback::from(move |_: MouseEvent| {
            if let Some(s) = slot.borrow_mut().take() {
                report(PanelAction::Disconnecting);
                s.close();
            }
        })
    };
    let streaming = st.stream == StreamState::On;
    let on_stream = {
        let (report, slot) = (report.clone(), slot.clone());
        Callback::from(move |_: MouseEvent| {
            let Some(s) = slot.borrow().clone() else {
                return;
            };
            let report = report.clone();
            spawn_local(async move {
                let r = if streaming { s.stop_stream(&report).await } else { s.start_stream(&report).await };
                if let Err(e) = r {
                    report(PanelAction::Stream(false));
                    report(PanelAction::Error(e));
                }
            });
        })
    };
    let geometry = p.solved_geometry.clone().or_else(crate::radio::test_geometry);
    let on_write = {
        let (report, slot, solved) = (report.clone(), slot.clone(), p.solved_geometry.clone());
        Callback::from(move |_: MouseEvent| {
            let Some(s) = slot.borrow().clone() else {
                return;
            };
            // Read at click time: the test hook may change without a re-render.
            let geometry = solved.clone().or_else(crate::radio::test_geometry);
            let report = report.clone();
            spawn_local(async move {
                let r = match &geometry {
                    Some(g) => s.write_geometry(g, &report).await,
                    None => Err(PanelError::NoGeometry),
                };
                if let Err(e) = r {
                    report(PanelAction::WriteFailed(e));
                }
            });
        })
    };
    let on_dismiss = {
        let report = report.clone();
        Callback::from(move |_: MouseEvent| report(PanelAction::DismissError))
    };

    let connected = matches!(st.phase, Phase::Connected { .. });
    let (link_state, link_text) = match &st.phase {
        Phase::Idle => ("idle", "Not connected.".to_owned()),
        Phase::Connecting(c) => ("connecting", format!("Connecting ({})…", c.label())),
        Phase::Connected { choice, device, uri } => (
            "connected",
            format!(
                "Connected via {} ({device}) on {uri}{}",
                choice.label(),
                st.protocol.map(|v| format!(", CRTP protocol {v}")).unwrap_or_default()
            ),
        ),
        Phase::Disconnecting => ("disconnecting", "Disconnecting…".to_owned()),
    };
    let toc = match st.toc {
        Some(t) if connected || st.toc_ready => html! {
            <p class="toc">
                <label for="toc-progress">{format!("{} TOC{}: ", t.which, if t.cached { " (cached)" } else { "" })}</label>
                <progress id="toc-progress" max={t.total.max(1).to_string()} value={t.done.to_string()}
                    data-which={t.which} data-done={t.done.to_string()} data-total={t.total.to_string()} data-cached={t.cached.to_string()}
                    data-ready={st.toc_ready.to_string()} />
                {format!(" {}/{}", t.done, t.total)}
            </p>
        },
        _ => html! {},
    };
    let bit = |m: u16, slot: u8| m & (1 << slot) != 0;
    let status_of = |slot: u8| match st.status {
        Some(s) => {
            let mut v = Vec::new();
            if bit(s.receive, slot) {
                v.push("receiving");
            }
            if bit(s.active, slot) {
                v.push("active");
            }
            if bit(s.cal_valid, slot) {
                v.push("calibrated");
            }
            if bit(s.geo_valid, slot) {
                v.push("geometry");
            }
            if v.is_empty() {
                "not seen".to_owned()
            } else {
                v.join(", ")
            }
        }
        None => "—".to_owned(),
    };
    let rows = st.bs.iter().map(|(&slot, r)| {
        let geo = r.origin.map_or("—".to_owned(), |o| format!("({:.3}, {:.3}, {:.3})", o[0], o[1], o[2]));
        let cal = r.calibration_uid.map_or("—".to_owned(), |u| format!("{u:08X}"));
        let rate = r.rate_hz.map_or("—".to_owned(), |h| format!("{h:.1}"));
        html! {
            <tr data-slot={slot.to_string()} data-geometry-valid={r.origin.is_some().to_string()}
                data-calibration-valid={r.calibration_uid.is_some().to_string()}>
                <td>{slot}</td><td class="geo">{geo}</td><td>{cal}</td><td class="rate">{rate}</td><td>{status_of(slot)}</td>
            </tr>
        }
    });
    let table = if st.bs.is_empty() {
        html! {}
    } else {
        html! {
            <table id="bs-table">
                <thead><tr><th>{"Slot"}</th><th>{"Geometry origin (m)"}</th><th>{"Calibration UID"}</th><th>{"Angles/s"}</th><th>{"Status"}</th></tr></thead>
                <tbody>{for rows}</tbody>
            </table>
        }
    };
    let bs_status = if streaming {
        let items = st.bs.iter().filter(|(_, r)| r.rate_hz.is_some_and(|h| h > 0.0)).map(|(&slot, r)| {
            let h = r.rate_hz.unwrap_or(0.0);
            html! { <li data-slot={slot.to_string()} data-rate={format!("{h:.1}")}>{format!("BS {slot}: {h:.1} angles/s, {}", status_of(slot))}</li> }
        });
        html! { <ul id="bs-status" data-lh-status={st.status.map(|s| s.status.to_string()).unwrap_or_default()}>{for items}</ul> }
    } else {
        html! {}
    };
    let (write_state, write_text) = match &st.write {
        WriteState::Idle => ("idle", String::new()),
        WriteState::Writing(n) => ("writing", format!("Writing {n} geometries and reading them back…")),
        WriteState::Persisting(m) => {
            ("verified", format!("Read-back verified (slots {}); storing to flash…", mask_slots(*m)))
        }
        WriteState::Persisted(m) => {
            ("persisted", format!("Geometry written, verified and stored in flash (slots {}).", mask_slots(*m)))
        }
        WriteState::Failed(e) => ("failed", format!("Writing failed, nothing stored: {e}")),
    };
    let writing = matches!(st.write, WriteState::Writing(_) | WriteState::Persisting(_));
    let error = match &st.error {
        Some(e) => html! {
            <div id="radio-error" class="error" role="alert">
                <p>{e.to_string()}</p>
                if let Some(a) = e.advice() { <p class="advice">{a}</p> }
                <button onclick={on_dismiss}>{"Dismiss"}</button>
            </div>
        },
        None => html! {},
    };
    let busy = st.busy();
    html! {
        <section class="panel" id="connection-panel">
            <h2>{"Crazyflie"}</h2>
            <p class="connect">
                <label for="radio-uri">{"URI "}</label>
                <input id="radio-uri" type="text" size="32" value={st.uri.clone()} oninput={on_uri} disabled={busy} />
                <button id="connect-radio" onclick={connect(LinkChoice::Radio)} disabled={busy}>{"Connect (Crazyradio)"}</button>
                <button id="connect-usb" onclick={connect(LinkChoice::Usb)} disabled={busy}>{"Connect (USB cable)"}</button>
                <button id="connect-sim" onclick={connect(LinkChoice::Sim)} disabled={busy}>{"Simulated Crazyflie"}</button>
                if let Some((_, d)) = &*known {
                    <button id="reconnect" onclick={on_reconnect} disabled={busy}
                        title="A device this page was allowed to use before: no chooser">
                        {format!("Reconnect {}", crate::usb::product_name(d))}
                    </button>
                }
                <button id="disconnect" onclick={on_disconnect} disabled={!connected}>{"Disconnect"}</button>
            </p>
            <p id="link-status" data-state={link_state}>{link_text}
                if connected { <span class="stats">{format!(" — {} transactions, {} acked", st.stats.0, st.stats.1)}</span> }
            </p>
            {error}
            {toc}
            if connected && st.toc_ready {
                <p class="actions">
                    <button id="angle-stream" onclick={on_stream} disabled={st.stream == StreamState::Switching}>
                        {if streaming { "Stop angle stream" } else { "Start angle stream" }}
                    </button>
                    <button id="write-geometry" onclick={on_write} disabled={writing || geometry.is_none()}
                        title={if geometry.is_none() { "Solve a session first" } else { "Write, verify by read-back, then store in flash" }}>
                        {"Write solved geometry"}
                    </button>
                </p>
            }
            {bs_status}
            if !write_text.is_empty() { <p id="write-status" data-state={write_state}>{write_text}</p> }
            {table}
            <details id="usb-help">
                <summary>{"USB help"}</summary>
                <ul>
                    <li>{"Use Chrome, Edge or Opera (desktop) or Chrome on Android, on an https:// or localhost page. Firefox and Safari have no WebUSB."}</li>
                    <li>{"Linux: create /etc/udev/rules.d/99-bitcraze.rules with"}
                        <pre>{"SUBSYSTEM==\"usb\", ATTRS{idVendor}==\"1915\", ATTRS{idProduct}==\"7777\", MODE=\"0664\", GROUP=\"plugdev\", TAG+=\"uaccess\"\nSUBSYSTEM==\"usb\", ATTRS{idVendor}==\"0483\", ATTRS{idProduct}==\"5740\", MODE=\"0664\", GROUP=\"plugdev\", TAG+=\"uaccess\""}</pre>
                        {"then sudo udevadm control --reload-rules && sudo udevadm trigger and replug (see README.md, \"Browser requirements\")."}</li>
                    <li>{"Windows: install the WinUSB driver with Zadig for \"Crazyradio PA USB Dongle\" / \"Crazyradio 2.0\" and \"Crazyflie 2.x (Interface 0)\". cfclient needs libusb-win32 instead."}</li>
                    <li>{"Only one program can use a radio at a time: close cfclient or other lhgeo tabs."}</li>
                </ul>
            </details>
        </section>
    }
}
