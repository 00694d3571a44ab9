//! The connection panel (a leaf): connect over a Crazyradio, the USB cable
//! or the simulated Crazyflie; TOC progress; angle stream with per-station
//! rates and status; the slots' geometry and calibration; write + verify +
//! persist the solved geometry, also to a list of other Crazyflies in turn;
//! disconnect. Data and callbacks only: what a
//! button does is a [`RadioCommand`] for the radio service.

use std::collections::BTreeMap;

use crate::messages::Judgement;
use lhgeo_geometry::describe::{station_label, station_number};
use lhgeo_geometry::{BsId, Calibration, Pose, SystemType};
use web_sys::HtmlInputElement;
use yew::prelude::*;

use lhgeo_crazyflie_link::plan::SlotChange;
use lhgeo_crazyflie_link::proto::CalibrationRecord;

use lhgeo_crazyflie_link::ClientError;

use crate::radio::event::{
    LinkChoice, RadioCommand, RadioError, SwarmStatus, SystemSwitch, SystemWrite, WriteProgress,
};
use crate::radio::CLASSROOM_URIS;
use crate::state::radio::{
    config_calibrations, system_name, CalibrationSource, Phase, RadioState, StreamState, WriteState,
};

/// Props of [`ConnectionPanel`].
#[derive(Properties, PartialEq, Clone)]
pub struct ConnectionPanelProps {
    /// The connection.
    pub radio: RadioState,
    /// The geometry "Write" would write (`world_from_bs` by id); `None`
    /// until something is solved or loaded.
    #[prop_or_default]
    pub geometry: Option<BTreeMap<BsId, Pose>>,
    /// The core's verdict on that geometry (`None`: not judged, e.g. a
    /// loaded system config). One that is not usable is written only after
    /// the user confirms with the reasons in front of them.
    #[prop_or_default]
    pub verdict: Option<Judgement>,
    /// The calibrations of that geometry's system config (a loaded cfclient
    /// file's; empty for a solve).
    #[prop_or_default]
    pub calibrations: BTreeMap<BsId, Calibration>,
    /// The Lighthouse system that geometry was solved for.
    #[prop_or_default]
    pub geometry_system: Option<SystemType>,
    /// Stations that may have moved since the geometry it holds was solved
    /// (crate::health), with the words for each.
    #[prop_or_default]
    pub moved: Vec<(BsId, String)>,
    /// Commands for the radio service.
    pub on_command: Callback<RadioCommand>,
    /// The URI field changed.
    pub on_uri: Callback<String>,
    /// Base stations of the simulated room chosen.
    pub on_sim_stations: Callback<u8>,
    /// The error was dismissed.
    pub on_dismiss: Callback<()>,
    /// The "other Crazyflies" URI list changed.
    pub on_swarm_uris: Callback<String>,
}

fn mask_stations(mask: u32) -> String {
    (0..32u8).filter(|i| mask & (1 << i) != 0).map(station_label).collect::<Vec<_>>().join(", ")
}

/// The panel.
#[function_component(ConnectionPanel)]
pub fn connection_panel(p: &ConnectionPanelProps) -> Html {
    let st = &p.radio;
    let cmd = |c: RadioCommand| p.on_command.reform(move |_: MouseEvent| c.clone());
    let connect =
        |choice: LinkChoice| cmd(RadioCommand::Connect { choice, uri: st.uri.clone(), sim_stations: st.sim_stations });
    let on_uri = p.on_uri.reform(|e: InputEvent| e.target_unchecked_into::<HtmlInputElement>().value());
    let streaming = st.stream == StreamState::On;
    // The connected Crazyflie gets an opened config's calibrations with the
    // geometry (as cfclient writes a loaded config); a solved session has
    // none, and the drone keeps what it decoded from the stations' light.
    let calibrations = config_calibrations(&p.calibrations);
    let with_geometry = |make: fn(SystemWrite) -> RadioCommand| {
        let (on_command, geometry, calibrations) = (p.on_command.clone(), p.geometry.clone(), calibrations.clone());
        Callback::from(move |_: MouseEvent| {
            if let Some(g) = &geometry {
                on_command.emit(make(SystemWrite { geometry: g.clone(), calibrations: calibrations.clone() }));
            }
        })
    };
    let on_write = with_geometry(RadioCommand::PlanWrite);
    // The system switch the user is being asked to confirm.
    let asking = use_state_eq(|| None::<SystemType>);
    let on_confirm = with_geometry(RadioCommand::WriteSystem);
    // "Write it anyway", asked afresh for every preview.
    let anyway = use_state_eq(|| false);
    {
        let anyway = anyway.clone();
        use_effect_with(st.write_plan.is_some(), move |_| anyway.set(false));
    }
    // The same two steps for writing to the other Crazyflies.
    let swarm_asking = use_state_eq(|| false);
    let swarm_anyway = use_state_eq(|| false);
    {
        let swarm_anyway = swarm_anyway.clone();
        use_effect_with(*swarm_asking, move |_| swarm_anyway.set(false));
    }
    let unfit = p.verdict.as_ref().filter(|v| !v.is_usable());
    // A geometry of the other system would be used with the wrong model:
    // never written, whatever the user says.
    let wrong_system = match (p.geometry_system, st.system()) {
        (Some(g), Some(d)) if g != d => Some(format!(
            "This geometry was solved for {}, but the Crazyflie runs {}: switch the system first (above), or solve \
             a session of this system.",
            system_name(g),
            system_name(d)
        )),
        _ => None,
    };
    let plan = st.write_plan.as_ref().map(|plan| {
        let rows = plan.slots.iter().map(|s| {
            let (class, what) = match s.change {
                SlotChange::Unchanged => ("same", "unchanged".to_owned()),
                SlotChange::New => ("new", "new geometry".to_owned()),
                SlotChange::Changed { position_delta_m, rotation_delta_rad } => (
                    "changed",
                    format!("moves {:.1} mm, turns {:.2}°", position_delta_m * 1e3, rotation_delta_rad.to_degrees()),
                ),
                SlotChange::Cleared => ("cleared", "cleared (its old geometry is erased)".to_owned()),
                SlotChange::Empty => ("empty", "stays empty".to_owned()),
            };
            let calibration = s.calibration.map(|c| {
                let uid = |r: &CalibrationRecord| format!("{:08X}", r.uid);
                let (class, text) = match (c.old.valid, c.record.valid) {
                    (false, false) => ("same", "stays empty".to_owned()),
                    _ if c.unchanged() => ("same", "unchanged".to_owned()),
                    (false, true) => ("new", format!("new (station {})", uid(&c.record))),
                    (true, true) if c.old.uid == c.record.uid => ("changed", format!("replaced (station {}, new values)", uid(&c.record))),
                    (true, true) => ("changed", format!("replaced (station {} → {})", uid(&c.old), uid(&c.record))),
                    (true, false) => ("cleared", format!("cleared (station {} is erased)", uid(&c.old))),
                };
                html! { <td class={class} data-calibration={class}>{text}</td> }
            });
            html! {
                <tr data-slot={s.slot.to_string()} class={class}>
                    <td>{station_number(s.slot)}</td><td>{what}</td>
                    { for calibration }
                    <td>{if s.persisted { "RAM and flash" } else { "RAM only (the firmware stores slots 1–10)" }}</td>
                </tr>
            }
        });
        let with_calibrations = plan.writes_calibrations();
        html! {
            <div id="write-plan" role="region" aria-label="What writing changes on the Crazyflie">
                <p>{"Writing replaces the whole system on the Crazyflie, as cfclient does: base stations not in this geometry are cleared."}
                    if with_calibrations {
                        {" The calibrations of the opened system config are written with it, and slots it has none for are cleared. \
                          The Crazyflie replaces one whose station id differs from the light it receives."}
                    }
                </p>
                <table>
                    <thead><tr><th>{"Base station"}</th><th>{"Geometry"}</th>
                        if with_calibrations { <th>{"Calibration"}</th> }
                        <th>{"Stored in"}</th></tr></thead>
                    <tbody>{for rows}</tbody>
                </table>
                if let Some(v) = unfit {
                    <div id="write-unfit" class="error" role="alert">
                        <p>{"This geometry is not fit to fly on:"}</p>
                        <ul>{ for v.reasons.iter().map(|r| html! { <li>{r.to_string()}</li> }) }</ul>
                        <label><input type="checkbox" id="write-anyway" checked={*anyway}
                            onchange={let a = anyway.clone(); move |e: Event| a.set(e.target_unchecked_into::<HtmlInputElement>().checked())} />
                            {" Write it anyway: I have read why it is not fit to fly"}</label>
                    </div>
                }
                if let Some(w) = &wrong_system { <p id="write-wrong-system" class="error" role="alert">{w.clone()}</p> }
                if let Some(w) = st.write_blocked() { <p id="write-blocked" class="error" role="alert">{format!("Not now: {w}.")}</p> }
                <button id="write-confirm" onclick={on_confirm}
                    disabled={st.writing() || (unfit.is_some() && !*anyway) || wrong_system.is_some() || st.write_blocked().is_some()}>
                    {"Write to the Crazyflie"}</button>
                {" "}<button id="write-cancel" onclick={cmd(RadioCommand::CancelWrite)}>{"Cancel"}</button>
            </div>
        }
    });
    let on_dismiss = p.on_dismiss.reform(|_: MouseEvent| ());
    let swarm = swarm_section(p, &calibrations, unfit, &swarm_asking, &swarm_anyway);

    let connected = st.connected();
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
        Some(t) if connected || st.ready => html! {
            <p class="toc">
                <label for="toc-progress">{format!("{} TOC{}: ", t.which, if t.cached { " (cached)" } else { "" })}</label>
                <progress id="toc-progress" max={t.total.max(1).to_string()} value={t.done.to_string()}
                    data-which={t.which} data-done={t.done.to_string()} data-total={t.total.to_string()} data-cached={t.cached.to_string()}
                    data-ready={st.ready.to_string()} />
                {format!(" {}/{}", t.done, t.total)}
            </p>
        },
        _ => html! {},
    };
    let bit = |m: u16, slot: BsId| slot < 16 && m & (1 << slot) != 0;
    let status_of = |slot: BsId| match st.status {
        Some(s) => {
            let mut v = Vec::new();
            if bit(s.bs_receive.0, slot) {
                v.push("receiving");
            }
            if bit(s.bs_active.0, slot) {
                v.push("active");
            }
            if bit(s.bs_cal_val.0, slot) {
                v.push("calibrated");
            }
            if bit(s.bs_geo_val.0, slot) {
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
    let rows = st.slots.iter().map(|(&slot, r)| {
        let geo = r.record.geometry.map_or("—".to_owned(), |g| {
            let o = g.translation.vector;
            format!("({:.3}, {:.3}, {:.3})", o[0], o[1], o[2])
        });
        let cal = r.record.calibration_uid().map_or("—".to_owned(), |u| format!("{u:08X}"));
        let rate = r.rate_hz.map_or("—".to_owned(), |h| format!("{h:.1}"));
        html! {
            <tr data-slot={slot.to_string()} data-geometry-valid={r.record.geometry.is_some().to_string()}
                data-calibration-valid={r.record.calibration.is_some().to_string()}>
                <td>{station_number(slot)}</td><td class="geo">{geo}</td><td>{cal}</td><td class="rate">{rate}</td><td>{status_of(slot)}</td>
            </tr>
        }
    });
    let table = if st.slots.is_empty() {
        html! {}
    } else {
        html! {
            <table id="bs-table">
                <thead><tr><th>{"Base station"}</th><th>{"Geometry origin (m)"}</th><th>{"Calibration UID"}</th><th>{"Angles/s"}</th><th>{"Status"}</th></tr></thead>
                <tbody>{for rows}</tbody>
            </table>
        }
    };
    let bs_status = if streaming {
        let items = st.slots.iter().filter(|(_, r)| r.rate_hz.is_some_and(|h| h > 0.0)).map(|(&slot, r)| {
            let h = r.rate_hz.unwrap_or(0.0);
            html! { <li data-slot={slot.to_string()} data-rate={format!("{h:.1}")}>{format!("{}: {h:.1} angles/s, {}", station_label(slot), status_of(slot))}</li> }
        });
        html! { <ul id="bs-status" data-lh-status={st.status.map(|s| s.status.to_string()).unwrap_or_default()}>{for items}</ul> }
    } else {
        html! {}
    };
    let (write_state, write_text) = match &st.write {
        WriteState::Idle => ("idle", String::new()),
        WriteState::Progress(WriteProgress::Writing(n)) => {
            ("writing", format!("Writing {n} geometries and reading them back…"))
        }
        WriteState::Progress(WriteProgress::Verified(m)) => {
            ("verified", format!("Read-back verified ({}); storing to flash…", mask_stations(*m)))
        }
        WriteState::Progress(WriteProgress::Persisted { written, cleared, calibrations }) => (
            "persisted",
            format!(
                "Geometry written, verified and stored in flash ({}).{}{}",
                mask_stations(*written),
                if *cleared == 0 { String::new() } else { format!(" Cleared: {}.", mask_stations(*cleared)) },
                if *calibrations == 0 {
                    String::new()
                } else {
                    format!(" Calibration written: {}.", mask_stations(*calibrations))
                }
            ),
        ),
        // A part-way failure says itself what RAM and flash hold now.
        WriteState::Progress(WriteProgress::Failed(e @ RadioError::Client(ClientError::PartialWrite { .. }))) => {
            ("partial", e.to_string())
        }
        WriteState::Progress(WriteProgress::Failed(e)) => {
            ("failed", format!("Writing failed before anything was written; the Crazyflie is unchanged: {e}"))
        }
        WriteState::Progress(WriteProgress::Restoring) => {
            ("restoring", "Putting back what the Crazyflie held before the write…".to_owned())
        }
        WriteState::Progress(WriteProgress::Restored(m)) => (
            "restored",
            format!(
                "Restored: the Crazyflie's RAM holds what it had before the write again ({}); the restore stored \
                 nothing in flash.",
                if *m == 0 { "nothing needed rewriting".to_owned() } else { format!("rewrote {}", mask_stations(*m)) }
            ),
        ),
    };
    let restorable = matches!(
        &st.write,
        WriteState::Progress(WriteProgress::Failed(RadioError::Client(ClientError::PartialWrite { .. })))
    );
    // The live status matrix: every station id the deck can hear, what the
    // Crazyflie knows of it (from the status log block, twice a second).
    let matrix = st.status.map(|s| {
        let n = if s.bs_available.0 == 0 { 16 } else { 16 - s.bs_available.0.leading_zeros() as u8 };
        let row = |label: &'static str, key: &'static str, mask: u16, warn: bool| {
            html! {
                <tr data-row={key}>
                    <th scope="row">{label}</th>
                    { for (0..n).map(|b| {
                        let on = bit(mask, b);
                        let class = match (on, warn) { (true, true) => "warn", (true, false) => "on", _ => "off" };
                        html! { <td class={class} data-bs={b.to_string()} title={format!("{}: {}{}", station_label(b), label, if on { "" } else { " — no" })}>
                            {if on { "●" } else { "·" }}</td> }
                    }) }
                </tr>
            }
        };
        html! {
            <table id="status-matrix" aria-label="Live status of every base station">
                <thead><tr><th></th>{ for (0..n).map(|b| html! { <th scope="col">{station_number(b)}</th> }) }</tr></thead>
                <tbody>
                    {row("receiving", "receiving", s.bs_receive.0, false)}
                    {row("calibration valid", "calibrated", s.bs_cal_val.0, false)}
                    {row("geometry valid", "geometry", s.bs_geo_val.0, false)}
                    {row("calibration changed since the geometry", "changed", s.bs_cal_ud.0 & s.bs_geo_val.0, true)}
                </tbody>
            </table>
        }
    });
    let system = st.system_type.map(|v| match st.system() {
        Some(t) => system_name(t).to_owned(),
        None => format!("unknown system type {v}"),
    });
    let other = |t: SystemType| if t == SystemType::Lh1 { SystemType::Lh2 } else { SystemType::Lh1 };
    let switching = matches!(st.system_switch, Some(SystemSwitch::Switching(_)));
    let on_ask = {
        let (asking, to) = (asking.clone(), st.system().map(other));
        Callback::from(move |_: MouseEvent| asking.set(to))
    };
    let confirm_switch = asking.map(|to| {
        let yes = {
            let (asking, on_command) = (asking.clone(), p.on_command.clone());
            Callback::from(move |_: MouseEvent| {
                asking.set(None);
                on_command.emit(RadioCommand::SetSystemType(to));
            })
        };
        let no = {
            let asking = asking.clone();
            Callback::from(move |_: MouseEvent| asking.set(None))
        };
        html! {
            <div id="system-switch-confirm" role="alertdialog" aria-label="Switch the Lighthouse system" class="warn">
                <p>{st.switch_warning(to)}</p>
                <button id="system-switch-yes" onclick={yes}>{format!("Switch to {} and erase", system_name(to))}</button>
                {" "}<button id="system-switch-no" onclick={no}>{"Keep the current system"}</button>
            </div>
        }
    });
    let switch_status = st.system_switch.as_ref().map(|s| {
        let (state, text, again) = match s {
            SystemSwitch::Switching(t) => {
                ("switching", format!("Switching to {}: waiting for the deck to see a base station…", system_name(*t)), None)
            }
            SystemSwitch::Pending(t) => (
                "pending",
                format!(
                    "Not switched yet: the Crazyflie applies {} when its deck sees a base station, and it sees none \
                     now. Writing is refused until then, because the switch would erase what was written.",
                    system_name(*t)
                ),
                Some(*t),
            ),
            SystemSwitch::Done { to, changed: true } => (
                "done",
                format!(
                    "The Crazyflie runs {} now; its geometry and calibration in RAM were erased. Capture and write a \
                     geometry of this system.",
                    system_name(*to)
                ),
                None,
            ),
            SystemSwitch::Done { to, changed: false } => {
                ("unchanged", format!("The Crazyflie already ran {}: nothing was erased.", system_name(*to)), None)
            }
            SystemSwitch::Failed(e) => ("failed", format!("The system could not be switched: {e}"), None),
        };
        html! {
            <p id="system-switch-status" data-state={state} role="status">{text}
                if let Some(t) = again {
                    {" "}<button id="system-switch-again" onclick={cmd(RadioCommand::SetSystemType(t))}>{"Check again"}</button>
                }
            </p>
        }
    });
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
                <label>{" in a room with "}
                    <select id="sim-stations" aria-label="Base stations in the simulated room" disabled={busy}
                        onchange={p.on_sim_stations.reform(|e: Event| e.target_unchecked_into::<web_sys::HtmlSelectElement>().value().parse().unwrap_or(2))}>
                        { for [2u8, 4, 8, 16].into_iter().map(|n| html! { <option value={n.to_string()} selected={n == st.sim_stations}>{n}</option> }) }
                    </select>{" base stations"}</label>
                if let Some((_, name)) = &st.known_device {
                    <button id="reconnect" onclick={cmd(RadioCommand::Reconnect)} disabled={busy}
                        title="A device this page was allowed to use before: no chooser">
                        {format!("Reconnect {name}")}
                    </button>
                }
                <button id="disconnect" onclick={cmd(RadioCommand::Disconnect)} disabled={!connected}>{"Disconnect"}</button>
            </p>
            <p id="link-status" data-state={link_state}>{link_text}
                if connected { <span class="stats">{format!(" — {} transactions, {} acked", st.stats.0, st.stats.1)}</span> }
            </p>
            {error}
            {toc}
            if connected && st.ready {
                <p class="actions">
                    <button id="angle-stream" onclick={cmd(RadioCommand::SetStream(!streaming))} disabled={st.stream == StreamState::Switching}>
                        {if streaming { "Stop angle stream" } else { "Start angle stream" }}
                    </button>
                    <button id="write-geometry" onclick={on_write} disabled={st.writing() || p.geometry.is_none() || st.write_blocked().is_some()}
                        title={match (p.geometry.is_none(), st.write_blocked()) {
                            (true, _) => "Solve a session first".to_owned(),
                            (false, Some(why)) => format!("Not now: {why}"),
                            (false, None) => "Shows what changes on the Crazyflie, then writes, verifies by read-back and stores in flash".to_owned(),
                        }}>
                        {"Write solved geometry…"}
                    </button>
                </p>
            }
            { for plan }
            if let Some(system) = system {
                <p id="system-type">{format!("System: {system}")}
                    if let (true, Some(t)) = (connected && st.ready, st.system()) {
                        {" "}<button id="switch-system" onclick={on_ask} disabled={switching || st.writing() || asking.is_some()}>
                            {format!("Switch to {}…", system_name(other(t)))}</button>
                    }
                </p>
            }
            { for confirm_switch }
            { for switch_status }
            { for matrix }
            {{
                let mut health = st.health();
                health.extend(p.moved.iter().cloned());
                if health.is_empty() { html! {} } else { html! {
                    <ul id="drone-health" aria-label="What is wrong with the geometry on the Crazyflie">
                        { for health.into_iter().map(|(b, text)| html! { <li data-bs={b.to_string()}>{text}</li> }) }
                    </ul>
                } }
            }}
            {bs_status}
            if !write_text.is_empty() {
                <p id="write-status" data-state={write_state} role="status">{write_text}
                    if restorable && connected {
                        {" "}<button id="write-restore" onclick={cmd(RadioCommand::RestoreGeometry)}>
                            {"Restore what was on the Crazyflie"}</button>
                    }
                </p>
            }
            {table}
            {swarm}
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

/// "Write to another Crazyflie": the URI list, the confirmation (with the
/// single write's "not fit to fly" rule), and each URI's outcome.
fn swarm_section(
    p: &ConnectionPanelProps,
    config_calibrations: &BTreeMap<BsId, CalibrationRecord>,
    unfit: Option<&Judgement>,
    asking: &UseStateHandle<bool>,
    anyway: &UseStateHandle<bool>,
) -> Html {
    let st = &p.radio;
    let uris = st.swarm_uri_list();
    let running = st.swarm_running;
    let on_input =
        p.on_swarm_uris.reform(|e: InputEvent| e.target_unchecked_into::<web_sys::HtmlTextAreaElement>().value());
    // Not while a link is being opened or closed: the dongle is being handed over.
    let settled = matches!(st.phase, Phase::Idle | Phase::Connected { .. });
    let can_start = p.geometry.is_some() && !uris.is_empty() && !running && settled;
    let on_ask = {
        let asking = asking.clone();
        Callback::from(move |_: MouseEvent| asking.set(true))
    };
    let on_no = {
        let asking = asking.clone();
        Callback::from(move |_: MouseEvent| asking.set(false))
    };
    let over = st.swarm_over();
    let classroom = over == LinkChoice::Sim;
    let source = st.swarm_calibrations(config_calibrations);
    let calibrations = source.as_ref().map(|(_, c)| c.clone()).unwrap_or_default();
    let on_yes = {
        let (asking, on_command, geometry, system, uris, calibrations) = (
            asking.clone(),
            p.on_command.clone(),
            p.geometry.clone(),
            p.geometry_system,
            uris.clone(),
            calibrations.clone(),
        );
        Callback::from(move |_: MouseEvent| {
            asking.set(false);
            if let Some(g) = &geometry {
                on_command.emit(RadioCommand::WriteToMany {
                    uris: uris.clone(),
                    geometry: g.clone(),
                    calibrations: calibrations.clone(),
                    over,
                    system,
                });
            }
        })
    };
    let on_stop = p.on_command.reform(|_: MouseEvent| RadioCommand::CancelWriteToMany);
    let n = uris.len();
    let title = match (p.geometry.is_none(), uris.is_empty(), running) {
        (true, _, _) => "Solve a session first",
        (_, true, _) => "List the Crazyflies' URIs first, one per line",
        (_, _, true) => "Writing to the listed Crazyflies now",
        _ => "Connects to each in turn; one whose slots already hold this geometry and calibration is skipped, the others are written, verified and stored in flash",
    };
    let where_ = if classroom { "in the simulated classroom" } else { "over the Crazyradio" };
    let calibration_note = match &source {
        None => "The system config has no calibrations and none was read from a Crazyflie, so each one's \
                 calibrations are left as they are."
            .to_owned(),
        Some((from, c)) => format!(
            "The calibrations of {} {} go with it, as cfclient writes a system config: a Crazyflie that has not \
             decoded them from the stations' light yet can use the stations at once.",
            c.keys().map(|&s| station_label(s)).collect::<Vec<_>>().join(", "),
            match from {
                CalibrationSource::Config => "in the system config",
                CalibrationSource::Crazyflie => "read from the Crazyflie",
            }
        ),
    };
    let confirm = (**asking && can_start).then(|| html! {
        <div id="swarm-confirm" role="region" aria-label="Write to the other Crazyflies">
            <p>{format!(
                "Writes this geometry to {n} Crazyfl{} {where_}, one after the other, replacing the whole \
                 system on each as the single write does. The link open now is closed first. A Crazyflie that already \
                 holds exactly this geometry and calibration is skipped; one of the other Lighthouse system is not written.",
                if n == 1 { "ie" } else { "ies" }
            )}</p>
            <p id="swarm-calibration">{calibration_note}</p>
            if let Some(v) = unfit {
                <div id="swarm-unfit" class="error" role="alert">
                    <p>{"This geometry is not fit to fly on:"}</p>
                    <ul>{ for v.reasons.iter().map(|r| html! { <li>{r.to_string()}</li> }) }</ul>
                    <label><input type="checkbox" id="swarm-anyway" checked={**anyway}
                        onchange={let a = anyway.clone(); move |e: Event| a.set(e.target_unchecked_into::<HtmlInputElement>().checked())} />
                        {" Write it anyway: I have read why it is not fit to fly"}</label>
                </div>
            }
            <button id="swarm-confirm-yes" onclick={on_yes} disabled={unfit.is_some() && !**anyway}>
                {format!("Write to {n} Crazyfl{}", if n == 1 { "ie" } else { "ies" })}</button>
            {" "}<button id="swarm-confirm-no" onclick={on_no}>{"Cancel"}</button>
        </div>
    });
    let rows = st.swarm.iter().map(|r| {
        let (state, text, advice) = match &r.status {
            SwarmStatus::Waiting => ("waiting", "waiting".to_owned(), None),
            SwarmStatus::Connecting => {
                ("connecting", "connecting and reading its base-station slots…".to_owned(), None)
            }
            SwarmStatus::Skipped => {
                ("skipped", "already up to date, skipped: every slot read back matches".to_owned(), None)
            }
            SwarmStatus::Written { written, cleared, geometry_changed, calibration } => {
                let mut text = format!("written, verified and stored in flash ({})", mask_stations(*written));
                if *cleared != 0 {
                    text += &format!("; cleared: {}", mask_stations(*cleared));
                }
                if !geometry_changed {
                    text += "; its geometry already matched";
                }
                match calibration {
                    None => {}
                    Some(c) if c.matched() => text += "; calibration already matched",
                    Some(c) => {
                        if c.written != 0 {
                            text += &format!("; calibration written: {}", mask_stations(u32::from(c.written)));
                        }
                        if c.cleared != 0 {
                            text += &format!("; calibration cleared: {}", mask_stations(u32::from(c.cleared)));
                        }
                    }
                }
                ("written", text, None)
            }
            SwarmStatus::Failed(e) => ("failed", format!("failed: {e}"), e.advice()),
            SwarmStatus::Cancelled => ("cancelled", "not tried: stopped before it".to_owned(), None),
        };
        html! {
            <li data-uri={r.uri.clone()} data-state={state} data-calibration={calibration_state(&r.status)}>{format!("{}: {text}", r.uri)}
                if let Some(a) = advice { {" — "}<span class="advice">{a}</span> }
            </li>
        }
    });
    html! {
        <div id="swarm">
            <h3>{"Write to other Crazyflies"}</h3>
            <p>
                <label for="swarm-uris">{"Other Crazyflies (one URI per line)"}</label><br />
                <textarea id="swarm-uris" rows="4" cols="34" value={st.swarm_uris.clone()} oninput={on_input}
                    disabled={running} placeholder={"radio://0/80/2M/E7E7E7E7E8"} aria-describedby="swarm-route" />
            </p>
            <p id="swarm-route" class="hint">{if classroom {
                format!("Written {where_} (no hardware): its Crazyflies answer at {}.", CLASSROOM_URIS.join(", "))
            } else {
                format!("Written {where_}.")
            }}</p>
            <p class="actions">
                <button id="write-to-many" onclick={on_ask} disabled={!can_start || **asking} {title}>{"Write to each…"}</button>
                if running {
                    {" "}<button id="swarm-cancel" onclick={on_stop}>{"Stop after this Crazyflie"}</button>
                }
            </p>
            { for confirm }
            if !st.swarm.is_empty() {
                // The live region wraps the list: a role on the <ul> itself would
                // take away its list semantics.
                <div id="swarm-status" role="status" aria-label="Writing to each Crazyflie" data-running={running.to_string()}>
                    <ul>{ for rows }</ul>
                </div>
            }
        </div>
    }
}

/// `data-calibration` of a row: what its calibration part did, for tests
/// and styles ("written", "matched", "none"; empty before the outcome).
fn calibration_state(status: &SwarmStatus) -> &'static str {
    match status {
        SwarmStatus::Written { calibration: Some(c), .. } if c.matched() => "matched",
        SwarmStatus::Written { calibration: Some(_), .. } => "written",
        SwarmStatus::Written { calibration: None, .. } => "none",
        _ => "",
    }
}
