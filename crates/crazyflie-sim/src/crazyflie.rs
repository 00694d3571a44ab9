//! The simulated Crazyflie: nRF51 radio side (safelink, TX queue) and STM32
//! services (platform, param, log, memory, Lighthouse, angle stream), after
//! radio spec §10.2. Time is passed in by the transports (`now`); the model
//! catches up lazily (angle stream, log blocks, delayed persist replies).

use std::collections::{BTreeMap, VecDeque};
use std::time::Duration;

use lhgeo_geometry::model::{lh1_of_lh2, lh2_of_lh1};
use lhgeo_geometry::sim::{add_noise, angles_of, BsLayout, SceneConfig};
use lhgeo_geometry::{BsVectors, Pose};
use nalgebra::{Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use lhgeo_crazyflie_protocol::crtp::platform::{self, VersionCommand, VersionReply};
use lhgeo_crazyflie_protocol::crtp::{Feature, ProtocolVersion};
use lhgeo_crazyflie_protocol::localization::{AngleStreamPacket, MatchedAngleStreamPacket};
use lhgeo_crazyflie_protocol::log::{LogBlock, LogControl, LogControlReply, LogType, LogValue, LogVar};
use lhgeo_crazyflie_protocol::param::ValueUpdated;

use lhgeo_crazyflie_protocol::crtp::{is_null_header, Channel, CrtpPacket, Port, HEADER_MASK, SAFELINK_ENABLE};
use lhgeo_crazyflie_protocol::lighthouse::{
    BsCalibration, BsGeometry, SystemType, CALIBRATION_BASE, MEM_TYPE as LH_MEM_TYPE, PAGE_SIZE,
};
use lhgeo_crazyflie_protocol::localization::{PersistReply, PersistRequest};
use lhgeo_crazyflie_protocol::log::{LogItemType, LogTocInfo, LogTocItem, LogTocReply};
use lhgeo_crazyflie_protocol::mem::{
    MemCount, MemInfo, MemReply, MemRequest, MemType, ReadReply as MemReadReply, WriteReply as MemWriteReply,
};
use lhgeo_crazyflie_protocol::param::{
    self as param_codec, ParamItemType, ParamTocItem, ParamWrite, ReadReply as ParamReadReply, SetByName,
    SetByNameReply, TocInfo, TocReply, TocRequest,
};
use lhgeo_crazyflie_protocol::safelink::SafelinkDevice;
use lhgeo_crazyflie_protocol::toc::toc_crc;
use lhgeo_crazyflie_protocol::usb::{RadioAddress, RadioChannel};
use lhgeo_crazyflie_protocol::Errno;

use lhgeo_crazyflie_link::proto::{DataRate, Value};

use crate::calibration_record;
use crate::room::RoomEffects;

/// Memory type code of the memory tester (crazyflie-firmware mem.h `MEM_TYPE_TESTER`).
const MEM_TYPE_TESTER: u8 = MemType::MemoryTester as u8;
/// Bytes of the padded geometry C struct the firmware reads from (lighthouse_geometry.h).
const LH_GEO_STRUCT: usize = BsGeometry::STRUCT_SIZE;
const LH_CALIB_SIZE: usize = BsCalibration::SIZE;
const GEO_VALID: usize = BsGeometry::VALID_OFFSET;
const CAL_VALID: usize = BsCalibration::VALID_OFFSET;
const LH_CALIB_BASE: u32 = CALIBRATION_BASE;
const LH_PAGE: u32 = PAGE_SIZE;

/// Where the deck is over time.
#[derive(Clone, Debug, PartialEq)]
pub enum DeckPath {
    /// Always at this `world_from_cf`.
    Fixed(Pose),
    /// Level, on a horizontal circle.
    Circle {
        /// Centre, m.
        center: [f64; 3],
        /// Radius, m.
        radius: f64,
        /// One lap, s.
        period_s: f64,
    },
    /// Through `world_from_cf` keyframes at the given times (sorted by time), linearly
    /// interpolated in between (position linearly, orientation by slerp); before the first
    /// and after the last keyframe the deck rests there.
    Keyframes(Vec<(Duration, Pose)>),
}

impl DeckPath {
    /// `world_from_cf` at time `t`.
    pub fn pose_at(&self, t: Duration) -> Pose {
        match self {
            DeckPath::Fixed(p) => *p,
            DeckPath::Circle { center, radius, period_s } => {
                let a = std::f64::consts::TAU * t.as_secs_f64() / period_s;
                Pose::from_parts(
                    Translation3::new(center[0] + radius * a.cos(), center[1] + radius * a.sin(), center[2]),
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a),
                )
            }
            DeckPath::Keyframes(keys) => {
                let Some(first) = keys.first() else { return Pose::identity() };
                let i = keys.partition_point(|(k, _)| *k <= t);
                if i == 0 {
                    return first.1;
                }
                let (t0, p0) = keys[i - 1];
                let Some(&(t1, p1)) = keys.get(i) else { return p0 };
                let span = (t1 - t0).as_secs_f64();
                let f = if span > 0.0 { (t - t0).as_secs_f64() / span } else { 1.0 };
                let translation = p0.translation.vector.lerp(&p1.translation.vector, f);
                let rotation = p0.rotation.try_slerp(&p1.rotation, f, 1e-9).unwrap_or(p1.rotation);
                Pose::from_parts(Translation3::from(translation), rotation)
            }
        }
    }

    /// Angular velocity of the deck in its own frame at `t`, rad/s (what its gyro measures),
    /// by a central difference of the orientation over ±5 ms.
    pub fn angular_velocity_in_cf(&self, t: Duration) -> Vector3<f64> {
        let h = Duration::from_millis(5);
        let (a, b) = (t.saturating_sub(h), t + h);
        let span = (b - a).as_secs_f64();
        let cf0_from_cf1 = self.pose_at(a).rotation.inverse() * self.pose_at(b).rotation;
        cf0_from_cf1.scaled_axis() / span
    }
}

/// The real (simulated) room — base stations, their calibrations and
/// visibility, from the geometry crate's scene simulator — and the moving deck.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// True `world_from_bs`, calibrations and visibility model (ids = slots).
    pub room: lhgeo_geometry::sim::Scene,
    /// Deck trajectory.
    pub deck: DeckPath,
}

impl Scene {
    /// The base stations of `config` with the deck on `deck`.
    pub fn from_config(config: &SceneConfig, deck: DeckPath) -> Scene {
        Scene { room: lhgeo_geometry::sim::Scene::new(config), deck }
    }

    /// `n` base stations on a ring (geometry presets: scene A's 2.9 m ring
    /// for n ≤ 8, the 6 m 16-BS ring above, without jitter and with 8 m
    /// range so every station sees the deck), the deck circling the centre
    /// at 0.5 m height.
    pub fn ring(n: u8) -> Scene {
        let mut cfg = if n <= 8 { SceneConfig::preset_a() } else { SceneConfig::preset_16_bs(0) };
        if let BsLayout::Ring(r) = &mut cfg.layout {
            r.count = n as usize;
            if n > 8 {
                r.jitter_angle = 0.0;
                r.jitter_position = 0.0;
            }
        }
        cfg.visibility.max_range = 8.0;
        Scene::from_config(&cfg, DeckPath::Circle { center: [0.0, 0.0, 0.5], radius: 0.4, period_s: 20.0 })
    }

    /// Slots of the scene's base stations.
    pub fn slots(&self) -> impl Iterator<Item = u8> + '_ {
        self.room.world_from_bs.keys().copied()
    }
}

/// A crazyflie-firmware release the simulated Crazyflie behaves as: its CRTP protocol
/// version (src/modules/interface/crtp.h `CRTP_PROTOCOL_VERSION` at each tag) decides which
/// messages it understands (see [`lhgeo_crazyflie_protocol::crtp::Feature`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum FirmwareRelease {
    /// 2023.11, protocol 7: no START_BLOCK_V2, no matched stream.
    R2023_11,
    /// 2024.10, protocol 8: START_BLOCK_V2, no matched stream.
    R2024_10,
    /// 2025.09, protocol 10: matched stream.
    R2025_09,
    /// 2026.08, protocol 12 (the default).
    R2026_08,
}

impl FirmwareRelease {
    /// Every release, oldest first.
    pub const ALL: [FirmwareRelease; 4] =
        [FirmwareRelease::R2023_11, FirmwareRelease::R2024_10, FirmwareRelease::R2025_09, FirmwareRelease::R2026_08];

    /// CRTP protocol version of the release.
    pub fn protocol(self) -> u8 {
        match self {
            FirmwareRelease::R2023_11 => 7,
            FirmwareRelease::R2024_10 => 8,
            FirmwareRelease::R2025_09 => 10,
            FirmwareRelease::R2026_08 => 12,
        }
    }

    /// The version string the platform port reports.
    pub fn version(self) -> &'static str {
        match self {
            FirmwareRelease::R2023_11 => "2023.11",
            FirmwareRelease::R2024_10 => "2024.10",
            FirmwareRelease::R2025_09 => "2025.09",
            FirmwareRelease::R2026_08 => "2026.08",
        }
    }
}

impl CrazyflieOptions {
    /// The default Crazyflie running `release`.
    pub fn release(release: FirmwareRelease) -> CrazyflieOptions {
        CrazyflieOptions {
            protocol_version: release.protocol(),
            firmware_version: release.version().to_string(),
            ..Default::default()
        }
    }

    fn supports(&self, feature: Feature) -> bool {
        ProtocolVersion(self.protocol_version).supports(feature)
    }
}

/// Configuration of the simulated Crazyflie.
#[derive(Clone, Debug, PartialEq)]
pub struct CrazyflieOptions {
    /// Radio channel it listens on.
    pub channel: u8,
    /// Data rate it listens on.
    pub datarate: DataRate,
    /// Address it listens on.
    pub address: [u8; 5],
    /// CRTP protocol version reported; it also gates the messages understood (START_BLOCK_V2
    /// from 8, the matched stream from 10). See [`CrazyflieOptions::release`].
    pub protocol_version: u8,
    /// Firmware version string reported.
    pub firmware_version: String,
    /// Override whether START_BLOCK_V2 is understood (`None`: from protocol 8, as released
    /// firmware; `Some(false)`: a build that reports a newer protocol but answers ENOEXEC).
    pub log_start_v2: Option<bool>,
    /// Lighthouse deck present (else no Lighthouse memory, no angles).
    pub lighthouse_deck: bool,
    /// Base-station slots N (firmware `CONFIG_DECK_LIGHTHOUSE_MAX_N_BS`, 2–16).
    pub slots: u8,
    /// Capacity of the downlink queue for best-effort packets (angle stream, log data).
    pub tx_queue: usize,
    /// Delay before the persist reply.
    pub persist_delay: Duration,
    /// Persist answers failure.
    pub persist_fails: bool,
    /// Angle packets per second per visible, calibrated base station.
    pub stream_rate_hz: f64,
    /// What the room does to the angles: noise, dropouts, reflections, stations at once
    /// (default [`RoomEffects::none`], a perfect room).
    pub room: RoomEffects,
    /// The room.
    pub scene: Scene,
    /// Scene base stations arrive calibrated at boot (as if OOTX was decoded).
    pub calibrated_at_boot: bool,
    /// Each station's first OOTX frame is decoded this long after its light
    /// is first seen, and the next ones every [`CrazyflieOptions::ootx_period`]
    /// while it is in view: a calibration whose uid or valid flag differs
    /// from RAM's replaces it and is stored to flash by the firmware itself
    /// (see `Crazyflie::ootx_decoded`). `None`: never (what the host wrote stays).
    pub ootx_delay: Option<Duration>,
    /// Time between two OOTX frames of a station in view: the frame is some
    /// 350 bits (preamble, length, 33-byte payload, CRC, stuffing) at one
    /// bit per LH2 rotation, about 7 s at 50 Hz.
    pub ootx_period: Duration,
    /// The nRF51 firmware knows safelink (very old builds do not echo `FF 05 01`).
    pub safelink_supported: bool,
    /// Extra filler params (makes the TOC realistic in size).
    pub filler_params: usize,
    /// RNG seed (stream phases, the room's occlusions, loss, noise and reflections).
    pub seed: u64,
}

impl Default for CrazyflieOptions {
    fn default() -> Self {
        CrazyflieOptions {
            channel: RadioChannel::CRAZYFLIE_DEFAULT.get(),
            datarate: DataRate::Rate2M,
            address: RadioAddress::DEFAULT.0,
            protocol_version: 12,
            firmware_version: "2026.08".to_string(),
            log_start_v2: None,
            lighthouse_deck: true,
            slots: 4,
            tx_queue: 16,
            persist_delay: Duration::from_millis(80),
            persist_fails: false,
            stream_rate_hz: 50.0,
            room: RoomEffects::none(),
            scene: Scene::ring(2),
            calibrated_at_boot: true,
            ootx_delay: Some(Duration::from_secs(2)),
            ootx_period: Duration::from_secs(7),
            safelink_supported: true,
            filler_params: 40,
            seed: 1,
        }
    }
}

/// Counters for tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CrazyflieStats {
    /// Non-null CRTP packets delivered to the STM32 (each once).
    pub uplink_delivered: u64,
    /// Retransmitted uplink packets dropped by safelink.
    pub uplink_duplicates: u64,
    /// Non-null packets popped from the TX queue into an ack (first time).
    pub downlink_popped: u64,
    /// Best-effort packets dropped because the TX queue was full.
    pub downlink_dropped: u64,
    /// Angle packets generated (queued or dropped).
    pub angles_generated: u64,
    /// Memory writes handled.
    pub mem_writes: u64,
    /// Persist commands executed.
    pub persists: u64,
    /// Matched-stream groups sent.
    pub matched_groups: u64,
    /// Rotations of a station in view not received: occluded ([`RoomEffects::occlusion`])
    /// or crowded out ([`RoomEffects::max_stations`]).
    pub angles_not_received: u64,
    /// Received rotations the deck decoded nothing of ([`RoomEffects::packet_loss`]).
    pub angles_lost: u64,
    /// Packets sent with a reflected sweep angle ([`RoomEffects::reflection_rate`]).
    pub angles_reflected: u64,
    /// User notifications run (13:0 command 3): LED sequences for success, for failure.
    pub notified: [u64; 2],
}

/// A parameter as the firmware declares it: its TOC type (value type and flags, which the
/// codec encodes) and its value.
struct Param {
    group: &'static str,
    name: String,
    item_type: ParamItemType,
    value: Value,
}

impl Param {
    /// A read-write, non-core parameter of its initial value's type.
    fn new(group: &'static str, name: impl Into<String>, value: Value) -> Param {
        Param { group, name: name.into(), item_type: ParamItemType::new(value.param_type()), value }
    }
    /// Part of the stable API (param.h `PARAM_CORE`).
    fn core(mut self) -> Param {
        self.item_type.core = true;
        self
    }
    /// Read-only (param.h `PARAM_RONLY`).
    fn read_only(mut self) -> Param {
        self.item_type.read_only = true;
        self
    }
}

struct LogTocVar {
    group: &'static str,
    name: &'static str,
    item_type: LogItemType,
}

struct Block {
    def: LogBlock,
    period: Option<Duration>,
    due: Duration,
}

/// The simulated Crazyflie.
pub struct SimCrazyflie {
    /// Configuration (scene may be changed between calls).
    pub opts: CrazyflieOptions,
    /// Counters.
    pub stats: CrazyflieStats,
    /// After the stream phases at boot: the room's loss, noise and reflections (a perfect
    /// room draws nothing).
    rng: ChaCha8Rng,
    /// When the deck last received each station (the places of [`RoomEffects::max_stations`]).
    received_at: BTreeMap<u8, Duration>,
    params: Vec<Param>,
    log_vars: Vec<LogTocVar>,
    blocks: BTreeMap<u8, Block>,
    /// RAM geometry records (52-byte C structs), by slot.
    geo_ram: Vec<[u8; LH_GEO_STRUCT]>,
    /// RAM calibration records, by slot.
    cal_ram: Vec<[u8; LH_CALIB_SIZE]>,
    /// Flash copies.
    geo_flash: Vec<Option<[u8; LH_GEO_STRUCT]>>,
    cal_flash: Vec<Option<[u8; LH_CALIB_SIZE]>>,
    cal_confirmed: u16,
    cal_updated: u16,
    tx: VecDeque<CrtpPacket>,
    // nRF51 safelink state
    safelink: SafelinkDevice,
    next_angle: BTreeMap<u8, Duration>,
    persist_due: Vec<(Duration, PersistReply)>,
    matched: Vec<(u8, [[f32; 4]; 2])>,
    matched_end: Duration,
    matched_group_id: u8,
    light_since: BTreeMap<u8, Duration>,
    /// When each station's next OOTX frame is decoded.
    ootx_next: BTreeMap<u8, Duration>,
    applied_system_type: u8,
    /// When the last radio packet from the host arrived (the firmware's link activity).
    last_packet: Option<Duration>,
    /// CRTP runs over USB, which has no activity timeout (usblink.c sets no isConnected, so
    /// crtp.c crtpIsConnected() is always true).
    on_usb: bool,
    now: Duration,
    /// After this many more memory writes, request a disconnect (test hook).
    pub disconnect_after_mem_writes: Option<u32>,
    /// Set when a test hook wants the transport to drop off the bus.
    pub disconnect_requested: bool,
    /// Flip a bit in the next this-many Lighthouse memory writes (acknowledged as OK) — a verify test hook.
    pub corrupt_mem_writes: u32,
    /// After this many more memory writes, flip a bit in the next one (acknowledged as OK):
    /// a record in the middle of a write that reads back wrong (test hook).
    pub corrupt_after_mem_writes: Option<u32>,
    /// The persist command stores the masked slots below this one and then fails, as the
    /// firmware's worker stops at the first slot it cannot store (test hook; see `handle`).
    pub persist_fails_at_slot: Option<u8>,
}

// Firmware errno values used in log-control replies.
const ENOENT: u8 = Errno::Enoent as u8;
const E2BIG: u8 = Errno::E2big as u8;
const ENOEXEC: u8 = Errno::Enoexec as u8;
const EEXIST: u8 = Errno::Eexist as u8;

impl SimCrazyflie {
    /// Boot a Crazyflie (loads flash, which starts empty).
    pub fn new(opts: CrazyflieOptions) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
        let n = opts.slots as usize;
        let mut params = vec![Param::new("locSrv", "enLhAngleStream", Value::U8(0)).core()];
        if opts.supports(Feature::MatchedAngleStream) {
            // crtp_localization_service.c: the params and their defaults (25 ms, 2 stations).
            params.extend([
                Param::new("locSrv", "enLhMtchStm", Value::U8(0)).core(),
                Param::new("locSrv", "maxTimeLhMtchStm", Value::U8(25)).core(),
                Param::new("locSrv", "minBsLhMtchStm", Value::U8(2)).core(),
            ]);
        }
        params.extend([
            Param::new("lighthouse", "systemType", Value::U8(SystemType::default() as u8)).core(),
            Param::new("lighthouse", "bsCalibReset", Value::U8(0)).core(),
            Param::new("lighthouse", "bsAvailable", Value::U16(((1u32 << n) - 1) as u16)).core().read_only(),
            Param::new("deck", "bcLighthouse4", Value::U8(opts.lighthouse_deck as u8)).core().read_only(),
            Param::new("firmware", "revision0", Value::U32(0x02a1_8fc2)).read_only(),
            Param::new("firmware", "revision1", Value::U16(0)).read_only(),
        ]);
        for i in 0..opts.filler_params {
            params.push(Param::new("sim", format!("gain{i:02}"), Value::F32(i as f32 * 0.5)));
        }
        let log_var = |group, name, value_type, core| LogTocVar {
            group,
            name,
            item_type: LogItemType { value_type, core, by_function: false },
        };
        let log_vars = ["bsAvailable", "bsReceive", "bsActive", "bsCalVal", "bsGeoVal", "bsCalCon", "bsCalUd"]
            .into_iter()
            .map(|name| log_var("lighthouse", name, LogType::U16, true))
            .chain([
                log_var("lighthouse", "status", LogType::U8, true),
                log_var("pm", "vbat", LogType::F32, false),
                // sensors.c: gyro.x/y/z, float deg/s in the body frame.
                log_var("gyro", "x", LogType::F32, true),
                log_var("gyro", "y", LogType::F32, true),
                log_var("gyro", "z", LogType::F32, true),
            ])
            .collect();
        let mut cf = SimCrazyflie {
            stats: CrazyflieStats::default(),
            params,
            log_vars,
            blocks: BTreeMap::new(),
            geo_ram: vec![[0; LH_GEO_STRUCT]; n],
            cal_ram: vec![[0; LH_CALIB_SIZE]; n],
            geo_flash: vec![None; n],
            cal_flash: vec![None; n],
            cal_confirmed: 0,
            cal_updated: 0,
            tx: VecDeque::new(),
            safelink: SafelinkDevice::new(),

            next_angle: BTreeMap::new(),
            persist_due: Vec::new(),
            matched: Vec::new(),
            matched_end: Duration::ZERO,
            matched_group_id: 0,
            light_since: BTreeMap::new(),
            ootx_next: BTreeMap::new(),
            applied_system_type: SystemType::default() as u8,
            last_packet: None,
            on_usb: false,
            now: Duration::ZERO,
            disconnect_after_mem_writes: None,
            disconnect_requested: false,
            corrupt_mem_writes: 0,
            corrupt_after_mem_writes: None,
            persist_fails_at_slot: None,
            rng: ChaCha8Rng::seed_from_u64(0),
            received_at: BTreeMap::new(),
            opts,
        };
        let slots: Vec<u8> = cf.opts.scene.slots().filter(|&s| (s as usize) < n).collect();
        for s in slots {
            if cf.opts.calibrated_at_boot {
                let rec = calibration_record(&cf.opts.scene.room.calibrations[&s]);
                cf.cal_ram[s as usize] = rec.to_bytes();
                cf.cal_flash[s as usize] = Some(rec.to_bytes());
                cf.cal_confirmed |= 1 << s;
            }
            let period = 1.0 / cf.opts.stream_rate_hz;
            cf.next_angle.insert(s, Duration::from_secs_f64(rng.random::<f64>() * period));
        }
        cf.rng = rng;
        cf
    }

    /// Power-cycle: RAM state lost, flash reloaded, link state reset.
    pub fn reboot(&mut self) {
        let n = self.opts.slots as usize;
        for i in 0..n {
            self.geo_ram[i] = self.geo_flash[i].unwrap_or([0; LH_GEO_STRUCT]);
            self.cal_ram[i] = self.cal_flash[i].unwrap_or([0; LH_CALIB_SIZE]);
        }
        self.blocks.clear();
        self.tx.clear();
        self.safelink = SafelinkDevice::new();
        self.light_since.clear();
        self.ootx_next.clear();
        if let Some(p) = self.param_mut("locSrv", "enLhAngleStream") {
            p.value = Value::U8(0);
        }
        // The applied type was stored to flash (lighthouse_storage.c
        // lighthouseStoragePersistSystemType()) and is restored at boot.
        let applied = self.applied_system_type;
        if let Some(p) = self.param_mut("lighthouse", "systemType") {
            p.value = Value::U8(applied);
        }
    }

    // ---------------------------------------------------- inspection ---

    /// RAM geometry record of `slot` (52 bytes).
    pub fn geometry_ram(&self, slot: u8) -> Option<[u8; LH_GEO_STRUCT]> {
        self.geo_ram.get(slot as usize).copied()
    }
    /// Flash geometry record of `slot`, if ever persisted.
    pub fn geometry_flash(&self, slot: u8) -> Option<[u8; LH_GEO_STRUCT]> {
        self.geo_flash.get(slot as usize).copied().flatten()
    }
    /// RAM calibration record of `slot` (61 bytes).
    pub fn calibration_ram(&self, slot: u8) -> Option<[u8; LH_CALIB_SIZE]> {
        self.cal_ram.get(slot as usize).copied()
    }
    /// Flash calibration record of `slot`, if ever persisted.
    pub fn calibration_flash(&self, slot: u8) -> Option<[u8; LH_CALIB_SIZE]> {
        self.cal_flash.get(slot as usize).copied().flatten()
    }
    /// A param's current value by group and name.
    pub fn param(&self, group: &str, name: &str) -> Option<Value> {
        self.params.iter().find(|p| p.group == group && p.name == name).map(|p| p.value)
    }
    /// Set a param as the firmware itself would (no reply is sent); `false` if it does not exist.
    pub fn set_param_by_name(&mut self, group: &str, name: &str, value: Value) -> bool {
        match self.params.iter().position(|p| p.group == group && p.name == name) {
            Some(i) => {
                self.set_param(i, value);
                true
            }
            None => false,
        }
    }
    fn param_mut(&mut self, group: &str, name: &str) -> Option<&mut Param> {
        self.params.iter_mut().find(|p| p.group == group && p.name == name)
    }
    /// Packets waiting in the TX queue.
    pub fn tx_len(&self) -> usize {
        self.tx.len()
    }

    // ----------------------------------------------------- nRF51 side ---

    /// One unicast ESB packet received over the air; returns the ack payload. Safelink is the
    /// codec's device state machine (crazyflie2-nrf-firmware src/esb.c); a build without
    /// safelink treats `FF 05 01` as any null packet.
    pub fn radio_packet(&mut self, now: Duration, payload: &[u8]) -> Vec<u8> {
        self.advance(now);
        self.last_packet = Some(now);
        self.on_usb = false;
        let Some(&h) = payload.first() else { return Vec::new() };
        let tx = &mut self.tx;
        let stats = &mut self.stats;
        let mut pop = || {
            let p = tx.pop_front()?;
            stats.downlink_popped += 1;
            Some(p)
        };
        if !self.opts.safelink_supported && payload == SAFELINK_ENABLE {
            return pop().map_or_else(|| vec![HEADER_MASK], |p| p.to_bytes());
        }
        let enabled = self.safelink.is_enabled();
        let Ok(out) = self.safelink.on_packet(payload, pop) else { return Vec::new() };
        match out.uplink {
            Some(p) => self.deliver(p),
            // A repeat of an uplink packet: the host did not see the ack.
            None if enabled && !is_null_header(h) => self.stats.uplink_duplicates += 1,
            None => {}
        }
        // Without safelink an empty ack is still a null packet (esb.c).
        if out.ack_payload.is_empty() {
            vec![HEADER_MASK]
        } else {
            out.ack_payload
        }
    }

    fn pop_tx(&mut self) -> Option<CrtpPacket> {
        let p = self.tx.pop_front()?;
        self.stats.downlink_popped += 1;
        Some(p)
    }

    /// A packet received over the USB link (no safelink; hal/src/usb.c drops OUTs over 31
    /// bytes).
    pub fn usb_packet(&mut self, now: Duration, bytes: &[u8]) {
        self.advance(now);
        self.on_usb = true;
        if let Ok(p) = CrtpPacket::try_from(bytes) {
            if !p.is_null() {
                self.deliver(p);
            }
        }
    }

    /// Next downlink packet for the USB link.
    pub fn usb_pop(&mut self, now: Duration) -> Option<Vec<u8>> {
        self.advance(now);
        self.pop_tx().map(|p| p.to_bytes())
    }

    fn deliver(&mut self, p: CrtpPacket) {
        self.stats.uplink_delivered += 1;
        self.handle(p);
    }

    /// Queue a reply (blocking send in the firmware: never dropped).
    fn reply(&mut self, p: CrtpPacket) {
        self.tx.push_back(p);
    }

    /// Queue a reply the codec built; one it cannot build is a simulator bug.
    fn reply_built(&mut self, p: lhgeo_crazyflie_protocol::Result<CrtpPacket>) {
        match p {
            Ok(p) => self.reply(p),
            Err(e) => debug_assert!(false, "simulator built an invalid reply: {e}"),
        }
    }

    /// Queue a best-effort packet (crtpSendPacket(): dropped when the queue is full).
    fn best_effort(&mut self, p: CrtpPacket) {
        if self.tx.len() >= self.opts.tx_queue {
            self.stats.downlink_dropped += 1;
        } else {
            self.reply(p);
        }
    }

    // ----------------------------------------------------- STM32 side ---

    fn handle(&mut self, p: CrtpPacket) {
        let d = p.data().to_vec();
        match (p.port(), p.channel().get()) {
            (Port::PLATFORM, 1) => {
                // platformservice.c versionCommandProcess(): the protocol version as an int32.
                let reply = match VersionCommand::decode_request(&d) {
                    Ok(VersionCommand::GetProtocolVersion) => VersionReply::ProtocolVersion(self.opts.protocol_version),
                    Ok(VersionCommand::GetFirmwareVersion) => {
                        VersionReply::FirmwareVersion(self.opts.firmware_version.clone())
                    }
                    Ok(VersionCommand::GetDeviceType) => VersionReply::DeviceType("CF21".into()),
                    Err(_) => return,
                };
                self.reply(reply.to_packet());
            }
            (Port::PLATFORM, 0) => {
                // platformservice.c platformCommandProcess(): the packet goes back, emptied
                // for a user notification (2025.09 on, which then runs the LED sequence);
                // firmware without it leaves an unknown command as it came.
                let knows = ProtocolVersion(self.opts.protocol_version).supports(Feature::UserNotification);
                match platform::decode_user_notification(&d) {
                    Ok(Some(success)) if knows => {
                        self.stats.notified[usize::from(!success)] += 1;
                        self.reply_built(CrtpPacket::new(Port::PLATFORM, Channel::C0, vec![]));
                    }
                    _ => self.reply_built(CrtpPacket::new(Port::PLATFORM, Channel::C0, d)),
                }
            }
            // The link echo channel sends the packet back.
            (Port::LINK, 0) => self.reply_built(CrtpPacket::new(Port::LINK, Channel::C0, d)),
            (Port::PARAM, c) => self.handle_param(c, &d),
            (Port::LOG, c) => self.handle_log(c, &d),
            (Port::MEM, _) => self.handle_mem(&p),
            (Port::LOCALIZATION, 1) => {
                // crtp_localization_service.c, LH_PERSIST_DATA: lhPersistDataWorker() stores the
                // masked records slot by slot and stops at the first slot that fails, then
                // answers [0x0B, 1|0] once flash is written.
                let Ok(req) = PersistRequest::decode(&d) else { return };
                let mut ok = !self.opts.persist_fails && self.opts.lighthouse_deck;
                if ok {
                    for i in 0..self.opts.slots {
                        if self.persist_fails_at_slot == Some(i) {
                            ok = false;
                            break;
                        }
                        if req.geo_mask().contains(i) {
                            self.geo_flash[i as usize] = Some(self.geo_ram[i as usize]);
                        }
                        if req.calib_mask().contains(i) {
                            self.cal_flash[i as usize] = Some(self.cal_ram[i as usize]);
                        }
                    }
                    self.stats.persists += 1;
                }
                self.persist_due.push((self.now + self.opts.persist_delay, PersistReply { result: ok as u8 }));
            }
            _ => {}
        }
    }

    fn param_crc(&self) -> u32 {
        toc_crc(self.params.iter().map(|p| (p.item_type.to_byte(), p.group, p.name.as_str())))
    }

    /// param_logic.c: TOC (paramTOCProcess), read (paramReadProcess), write
    /// (paramWriteProcess: echo, ENOENT, no reply at all for a read-only param) and
    /// SET_BY_NAME (paramSetByName).
    fn handle_param(&mut self, ch: u8, d: &[u8]) {
        match ch {
            0 => match TocRequest::decode(d) {
                Ok(TocRequest::GetInfo) => {
                    let info = TocInfo { count: self.params.len() as u16, crc: self.param_crc() };
                    self.reply_built(TocReply::Info(info).to_packet());
                }
                Ok(TocRequest::GetItem(id)) => {
                    let reply = match self.params.get(id as usize) {
                        Some(p) => TocReply::Item(ParamTocItem {
                            id,
                            item_type: p.item_type,
                            group: p.group.to_string(),
                            name: p.name.clone(),
                        }),
                        None => TocReply::ItemOutOfRange,
                    };
                    self.reply_built(reply.to_packet());
                }
                Err(_) => {}
            },
            1 => {
                let Ok(id) = param_codec::decode_read_request(d) else { return };
                let reply = match self.params.get(id as usize) {
                    Some(p) => ParamReadReply::ok(id, &p.value),
                    None => ParamReadReply::not_found(id),
                };
                self.reply_built(reply.to_packet());
            }
            2 => {
                let Ok(w) = ParamWrite::decode(d) else { return };
                let id = w.id();
                let Some(p) = self.params.get(id as usize) else {
                    return self.reply(ParamWrite::not_found_reply(id));
                };
                if p.item_type.read_only {
                    return; // the firmware sends no reply at all
                }
                if let Ok(v) = w.value(p.value.param_type()) {
                    self.set_param(id as usize, v);
                }
                self.reply(w.to_packet());
            }
            3 => {
                let Ok(req) = SetByName::decode(d) else { return };
                // paramSetByName(): ENOENT, then EINVAL for a type mismatch, and only then
                // EACCES for a read-only param.
                let result = match self.params.iter().position(|p| p.group == req.group() && p.name == req.name()) {
                    None => Errno::Enoent.code(),
                    Some(i) if self.params[i].value.param_type() != req.value().param_type() => Errno::Einval.code(),
                    Some(i) if self.params[i].item_type.read_only => Errno::Eacces.code(),
                    Some(i) => {
                        self.set_param(i, req.value());
                        0
                    }
                };
                let reply = SetByNameReply { group: req.group().to_string(), name: req.name().to_string(), result };
                self.reply_built(reply.to_packet());
            }
            _ => {}
        }
    }

    fn set_param(&mut self, i: usize, v: Value) {
        let (group, name) = (self.params[i].group, self.params[i].name.clone());
        self.params[i].value = v;
        match (group, name.as_str()) {
            // Writing lighthouse.systemType only changes the variable (param_logic.c paramSet());
            // the Lighthouse task applies it later, see `apply_system_type`.
            ("lighthouse", "bsCalibReset") if v.as_f64() != 0.0 => self.cal_updated = 0,
            _ => {}
        }
    }

    fn log_crc(&self) -> u32 {
        toc_crc(self.log_vars.iter().map(|v| (v.item_type.to_byte(), v.group, v.name)))
    }

    fn handle_log(&mut self, ch: u8, d: &[u8]) {
        match (ch, d.first()) {
            // log.c logTOCProcess(): 16 blocks, 128 variables in all.
            (0, Some(_)) => match TocRequest::decode(d) {
                Ok(TocRequest::GetInfo) => {
                    let info = LogTocInfo {
                        count: self.log_vars.len() as u16,
                        crc: self.log_crc(),
                        max_blocks: 16,
                        max_ops: 128,
                    };
                    self.reply_built(LogTocReply::Info(info).to_packet());
                }
                Ok(TocRequest::GetItem(id)) => {
                    let reply = match self.log_vars.get(id as usize) {
                        Some(v) => LogTocReply::Item(LogTocItem {
                            id,
                            item_type: v.item_type,
                            group: v.group.to_string(),
                            name: v.name.to_string(),
                        }),
                        None => LogTocReply::ItemOutOfRange,
                    };
                    self.reply_built(reply.to_packet());
                }
                Err(_) => {}
            },
            (1, Some(&cmd)) => {
                // log.c logControlProcess(): every command is answered [cmd, block, ret], an
                // unknown one with ENOEXEC.
                let block = d.get(1).copied().unwrap_or(0);
                let res = match LogControl::decode(d) {
                    Ok(LogControl::Reset) => {
                        self.blocks.clear();
                        0
                    }
                    Ok(LogControl::CreateBlock { block, vars }) => self.log_append(block, &vars, true),
                    Ok(LogControl::AppendBlock { block, vars }) => self.log_append(block, &vars, false),
                    // START_BLOCK_V2 only exists from protocol 8 (2024.10); older builds fall
                    // through to ENOEXEC.
                    Ok(LogControl::StartBlock { .. })
                        if !self.opts.log_start_v2.unwrap_or(self.opts.supports(Feature::LogStartV2)) =>
                    {
                        ENOEXEC
                    }
                    Ok(LogControl::StartBlock { block, period_ms }) => self.log_start(block, period_ms as u64),
                    // START_BLOCK: the period byte is in 10 ms units (`p.data[2]*10`).
                    Ok(LogControl::StartBlockV1 { block, period_10ms }) => {
                        self.log_start(block, period_10ms as u64 * 10)
                    }
                    Ok(LogControl::StopBlock { block }) => self.blocks.get_mut(&block).map_or(ENOENT, |b| {
                        b.period = None;
                        0
                    }),
                    Ok(LogControl::DeleteBlock { block }) => self.blocks.remove(&block).map_or(ENOENT, |_| 0),
                    Err(_) => ENOEXEC,
                };
                self.reply(LogControlReply { command: cmd, block, result: res }.to_packet());
            }
            _ => {}
        }
    }

    /// log.c logCreateBlockV2() / logAppendBlockV2(): ENOENT for an unknown variable, EEXIST
    /// for creating an existing block, ENOMEM when all 16 blocks are used, E2BIG past 26
    /// value bytes.
    fn log_append(&mut self, block: u8, vars: &[LogVar], create: bool) -> u8 {
        if vars.iter().any(|v| self.log_vars.get(v.id as usize).is_none()) {
            return ENOENT;
        }
        let existing = self.blocks.get(&block).map(|b| b.def.vars().to_vec());
        if create && existing.is_some() {
            return EEXIST;
        }
        // LOG_MAX_BLOCKS: 16 block slots.
        if create && self.blocks.len() >= 16 {
            return Errno::Enomem as u8;
        }
        if !create && existing.is_none() {
            return ENOENT;
        }
        let mut all = existing.unwrap_or_default();
        all.extend(vars.iter().copied());
        match LogBlock::new(block, all) {
            Ok(b) => {
                let entry =
                    self.blocks.entry(block).or_insert(Block { def: b.clone(), period: None, due: Duration::ZERO });
                entry.def = b;
                0
            }
            Err(_) => E2BIG,
        }
    }

    /// log.c logStartBlock(): ENOENT for an unknown block.
    fn log_start(&mut self, block: u8, period_ms: u64) -> u8 {
        let now = self.now;
        match self.blocks.get_mut(&block) {
            Some(b) => {
                b.period = Some(Duration::from_millis(period_ms.max(1)));
                b.due = now;
                0
            }
            None => ENOENT,
        }
    }

    fn mem_count(&self) -> u8 {
        1 + self.opts.lighthouse_deck as u8
    }

    fn lh_size(&self) -> u32 {
        LH_CALIB_BASE + self.opts.slots as u32 * LH_CALIB_SIZE as u32
    }

    /// crtp_mem.c: count, info, read, write. A request for an id at or above the count, a read
    /// over 24 bytes or a write over 25 halts or corrupts the real firmware (mem.c asserts):
    /// the codec's device-side decoder refuses it, and so does the simulator, loudly.
    fn handle_mem(&mut self, p: &CrtpPacket) {
        let count = MemCount::new(self.mem_count());
        let req = match MemRequest::decode(p, count) {
            Ok(r) => r,
            Err(e) => panic!("memory request the firmware would halt or corrupt on: {e}"),
        };
        let reply = match req {
            MemRequest::GetCount => MemReply::Count(count),
            MemRequest::GetInfo(id) => {
                let (type_code, size) =
                    if id.get() == 0 { (MEM_TYPE_TESTER, 0x1000) } else { (LH_MEM_TYPE, self.lh_size()) };
                MemReply::Info(MemInfo { id: id.get(), type_code, size, serial: vec![0; 8] })
            }
            MemRequest::Read { id, addr, len } => match self.mem_read(id.get(), addr, usize::from(len.get())) {
                Some(data) => MemReply::Read(MemReadReply { id: id.get(), addr, status: 0, data }),
                None => {
                    MemReply::Read(MemReadReply { id: id.get(), addr, status: Errno::Eio.code(), data: Vec::new() })
                }
            },
            MemRequest::Write { id, addr, data } => {
                self.stats.mem_writes += 1;
                let ok = self.mem_write(id.get(), addr, data.as_bytes());
                if let Some(n) = self.disconnect_after_mem_writes.as_mut() {
                    *n = n.saturating_sub(1);
                    if *n == 0 {
                        self.disconnect_after_mem_writes = None;
                        self.disconnect_requested = true;
                    }
                }
                MemReply::Write(MemWriteReply { id: id.get(), addr, status: if ok { 0 } else { Errno::Eio.code() } })
            }
        };
        self.reply_built(reply.to_packet());
    }

    /// (slot, offset, is_calibration) of a Lighthouse address range, if allowed.
    fn lh_range(&self, addr: u32, len: usize) -> Option<(usize, usize, bool)> {
        let cal = addr >= LH_CALIB_BASE;
        let rel = if cal { addr - LH_CALIB_BASE } else { addr };
        let (slot, off) = ((rel / LH_PAGE) as usize, (rel % LH_PAGE) as usize);
        let limit = if cal { LH_CALIB_SIZE } else { LH_GEO_STRUCT };
        (slot < self.opts.slots as usize && off + len <= limit).then_some((slot, off, cal))
    }

    fn mem_read(&self, id: u8, addr: u32, len: usize) -> Option<Vec<u8>> {
        if id == 0 {
            return (addr as usize + len <= 0x1000)
                .then(|| (0..len).map(|i| ((addr as usize + i) & 0xFF) as u8).collect());
        }
        let (slot, off, cal) = self.lh_range(addr, len)?;
        Some(if cal {
            self.cal_ram[slot][off..off + len].to_vec()
        } else {
            self.geo_ram[slot][off..off + len].to_vec()
        })
    }

    fn mem_write(&mut self, id: u8, addr: u32, data: &[u8]) -> bool {
        if id == 0 {
            return addr as usize + data.len() <= 0x1000;
        }
        let Some((slot, off, cal)) = self.lh_range(addr, data.len()) else { return false };
        let mut data = data.to_vec();
        let scheduled = match self.corrupt_after_mem_writes {
            Some(0) => {
                self.corrupt_after_mem_writes = None;
                true
            }
            Some(n) => {
                self.corrupt_after_mem_writes = Some(n - 1);
                false
            }
            None => false,
        };
        let next = self.corrupt_mem_writes > 0;
        if next {
            self.corrupt_mem_writes -= 1;
        }
        if scheduled || next {
            data[0] ^= 0x40;
        }
        let data = &data[..];
        // Any write first clears the record's valid flag, then copies.
        if cal {
            self.cal_ram[slot][CAL_VALID] = 0;
            self.cal_ram[slot][off..off + data.len()].copy_from_slice(data);
        } else {
            self.geo_ram[slot][GEO_VALID] = 0;
            self.geo_ram[slot][off..off + data.len()].copy_from_slice(data);
        }
        true
    }

    /// Does any base station's light reach the deck at `t` (the deck then sends non-sync
    /// frames, whatever the pulse processor makes of them)?
    fn light_at(&self, t: Duration) -> bool {
        let room = &self.opts.scene.room;
        let world_from_cf = self.opts.scene.deck.pose_at(t);
        self.opts.lighthouse_deck
            && room.world_from_bs.iter().any(|(&s, bs)| s < self.opts.slots && room.is_visible(bs, &world_from_cf))
    }

    /// lighthouse_core.c lighthouseUpdateSystemType(), called for every non-sync deck frame:
    /// a changed `systemType` switches the pulse processor, sets the available map (LH1: 2
    /// stations, LH2: all slots), clears geometry and calibration in RAM
    /// (`memset(&lighthouseCoreState, 0, …)`) and stores the type. Without light nothing
    /// happens, however long ago the param was written.
    fn apply_system_type(&mut self, now: Duration) {
        let wanted = self.param_u8("lighthouse", "systemType");
        if wanted == self.applied_system_type || SystemType::try_from(wanted).is_err() || !self.light_at(now) {
            return;
        }
        self.applied_system_type = wanted;
        for r in &mut self.geo_ram {
            *r = [0; LH_GEO_STRUCT];
        }
        for r in &mut self.cal_ram {
            *r = [0; LH_CALIB_SIZE];
        }
        self.cal_confirmed = 0;
        self.light_since.clear();
        self.ootx_next.clear();
        let available = self.available_map();
        if let Some(p) = self.param_mut("lighthouse", "bsAvailable") {
            p.value = Value::U16(available);
        }
    }

    /// `bsAvailable` for the applied system type (lighthouse_core.c
    /// lighthouseUpdateSystemType(): 3 for LH1, every slot for LH2).
    fn available_map(&self) -> u16 {
        if self.applied_system_type == SystemType::Lh1 as u8 {
            0b11
        } else {
            ((1u32 << self.opts.slots) - 1) as u16
        }
    }

    /// The system type the Lighthouse task runs (1 LH1, 2 LH2); the param may differ until
    /// the deck sees light.
    pub fn applied_system_type(&self) -> u8 {
        self.applied_system_type
    }

    /// The room and the deck's path.
    pub fn scene(&self) -> &Scene {
        &self.opts.scene
    }

    /// Move the deck along `path` from now on (the page's classroom mode does this).
    pub fn set_deck_path(&mut self, path: DeckPath) {
        self.opts.scene.deck = path;
    }

    /// A whole OOTX frame of station `slot` was decoded (lighthouse_core.c
    /// useCalibrationData()): the station's calibration replaces RAM's when its uid or
    /// valid flag differs, and is then stored to flash in the background
    /// (lighthouseStoragePersistCalibDataBackground()); `bsCalUd` becomes whether RAM's
    /// was valid. Every frame confirms (`bsCalCon`). A calibration the host wrote with the
    /// station's own uid therefore stays; one with another uid is replaced.
    fn ootx_decoded(&mut self, slot: u8) {
        let i = slot as usize;
        let Some(c) = self.opts.scene.room.calibrations.get(&slot) else { return };
        let new = calibration_record(c);
        self.cal_confirmed |= 1 << slot;
        let current = BsCalibration::try_from(&self.cal_ram[i][..]).ok();
        let was_valid = self.cal_ram[i][CAL_VALID] != 0;
        if current.is_some_and(|cur| cur.uid == new.uid && cur.valid == new.valid) {
            return;
        }
        let rec = new.to_bytes();
        self.cal_ram[i] = rec;
        self.cal_flash[i] = Some(rec);
        if was_valid {
            self.cal_updated |= 1 << slot;
        } else {
            self.cal_updated &= !(1 << slot);
        }
    }

    fn valid_mask(&self, cal: bool) -> u16 {
        (0..self.opts.slots as usize)
            .filter(|&i| if cal { self.cal_ram[i][CAL_VALID] != 0 } else { self.geo_ram[i][GEO_VALID] != 0 })
            .fold(0, |m, i| m | (1 << i))
    }

    /// Exact angles of the deck's sensors from base station `slot` at time `t`, if in view
    /// (field of view, range and incidence: the geometry crate's [`Visibility`]), before the
    /// room's effects. The scene's stations are LH2: in LH1 mode the pulse processor decodes
    /// none of them.
    ///
    /// [`Visibility`]: lhgeo_geometry::sim::Visibility
    pub fn angles_at(&self, slot: u8, t: Duration) -> Option<[[f32; 4]; 2]> {
        self.exact_angles(slot, t).map(|v| [v.0.map(|a| a.horizontal as f32), v.0.map(|a| a.vertical as f32)])
    }

    fn exact_angles(&self, slot: u8, t: Duration) -> Option<BsVectors> {
        let (world_from_bs, world_from_cf) = self.in_view(slot, t)?;
        Some(angles_of(&self.opts.scene.room.deck, &(world_from_bs.inverse() * world_from_cf)))
    }

    /// `(world_from_bs, world_from_cf)` when station `slot` is in view of the deck at `t`.
    fn in_view(&self, slot: u8, t: Duration) -> Option<(Pose, Pose)> {
        if self.applied_system_type != SystemType::Lh2 as u8 {
            return None;
        }
        let room = &self.opts.scene.room;
        let world_from_bs = room.world_from_bs.get(&slot)?;
        let world_from_cf = self.opts.scene.deck.pose_at(t);
        room.is_visible(world_from_bs, &world_from_cf).then_some((*world_from_bs, world_from_cf))
    }

    /// The stations the deck would receive at `t` without hand-over delays: in view, not
    /// occluded, and among the [`RoomEffects::max_stations`] strongest, strongest first.
    pub fn strongest_at(&self, t: Duration) -> Vec<u8> {
        let fx = &self.opts.room;
        let mut seen: Vec<u8> = self
            .opts
            .scene
            .slots()
            .filter(|&s| s < self.opts.slots && self.in_view(s, t).is_some() && !fx.occluded(self.opts.seed, s, t))
            .collect();
        if let Some(k) = fx.max_stations {
            let strength = |s: &u8| self.strength(*s, t);
            seen.sort_by(|a, b| strength(b).total_cmp(&strength(a)).then(a.cmp(b)));
            seen.truncate(k);
        }
        seen
    }

    /// How strong station `slot`'s light is at the deck at `t`: cos(incidence) / range²
    /// (the irradiance of a beam on the deck's sensor plane, up to the station's power).
    fn strength(&self, slot: u8, t: Duration) -> f64 {
        let Some(bs) = self.opts.scene.room.world_from_bs.get(&slot) else { return f64::NEG_INFINITY };
        let cf = self.opts.scene.deck.pose_at(t);
        let to_bs = bs.translation.vector - cf.translation.vector;
        let r2 = to_bs.norm_squared();
        (cf.rotation * Vector3::z()).dot(&to_bs) / (r2 * r2.sqrt())
    }

    /// Does the deck receive station `slot`'s rotation at `t` (in view, not occluded, and
    /// with a place among [`RoomEffects::max_stations`])? A station keeps its place while it
    /// was received within [`RoomEffects::handover`]; a newly strongest one waits for a free
    /// place. Not a firmware rule: the product's "at most 4 stations per sample" as a
    /// receiver that tracks that many (the matched stream's own cap is
    /// crtp_localization_service.c `LH_MATCHED_STREAM_MAX_BS_COUNT`, see `matched_add`).
    fn receive(&mut self, slot: u8, t: Duration) -> bool {
        if self.in_view(slot, t).is_none() {
            return false;
        }
        let fx = self.opts.room;
        let refused = if fx.occluded(self.opts.seed, slot, t) {
            true
        } else if let Some(k) = fx.max_stations {
            let held = |s: &u8, r: &Duration| *s != slot && *r + fx.handover > t;
            let holds = self.received_at.get(&slot).is_some_and(|&r| r + fx.handover > t);
            let others = self.received_at.iter().filter(|(s, r)| held(s, r)).count();
            let refused = !self.strongest_at(t).contains(&slot) || (!holds && others >= k);
            if !refused {
                self.received_at.insert(slot, t);
            }
            refused
        } else {
            false
        };
        if refused {
            self.stats.angles_not_received += 1;
        }
        !refused
    }

    /// The packet the room makes of a received rotation's exact angles: `None` when lost,
    /// else with noise and possibly a reflection ([`RoomEffects`]).
    fn room_angles(&mut self, exact: BsVectors) -> Option<[[f32; 4]; 2]> {
        let fx = self.opts.room;
        let rng = &mut self.rng;
        if fx.packet_loss > 0.0 && rng.random_bool(fx.packet_loss.clamp(0.0, 1.0)) {
            self.stats.angles_lost += 1;
            return None;
        }
        let mut v = exact.0;
        if fx.noise.sigma > 0.0 {
            v = v.map(|a| add_noise(&a, &fx.noise, rng));
        }
        if fx.reflection_rate > 0.0 && rng.random_bool(fx.reflection_rate.clamp(0.0, 1.0)) {
            // A reflected beam reaches one sensor at the wrong instant of one sweep: that one
            // sweep angle is off, the sensor's other sweep and the other sensors are not.
            let [lo, hi] = fx.reflection_offset;
            let size = if hi > lo { rng.random_range(lo..=hi) } else { lo };
            let offset = if rng.random_bool(0.5) { size } else { -size };
            let k = rng.random_range(0..4);
            let mut sweeps = lh2_of_lh1(&v[k]);
            if rng.random_bool(0.5) {
                sweeps.first += offset;
            } else {
                sweeps.second += offset;
            }
            v[k] = lh1_of_lh2(&sweeps);
            self.stats.angles_reflected += 1;
        }
        Some([v.map(|a| a.horizontal as f32), v.map(|a| a.vertical as f32)])
    }

    fn receive_mask(&self, t: Duration) -> u16 {
        self.strongest_at(t).into_iter().fold(0, |m, s| m | (1 << s))
    }

    /// The value of log variable `id` now, in the variable's type.
    fn log_value(&self, id: u16, ty: LogType) -> LogValue {
        let cal = self.valid_mask(true);
        let geo = self.valid_mask(false);
        let rx = if self.opts.lighthouse_deck { self.receive_mask(self.now) } else { 0 };
        let active = rx & cal & geo;
        let v: f64 = match id {
            0 => self.available_map().into(),
            1 => rx.into(),
            2 => active.into(),
            3 => cal.into(),
            4 => geo.into(),
            5 => self.cal_confirmed.into(),
            6 => self.cal_updated.into(),
            // lighthouse_position_est.c: 0 not receiving, 1 missing data, 2 estimating.
            7 => {
                if active != 0 {
                    2.0
                } else if rx != 0 {
                    1.0
                } else {
                    0.0
                }
            }
            9..=11 => self.opts.scene.deck.angular_velocity_in_cf(self.now)[id as usize - 9].to_degrees(),
            _ => 3.7,
        };
        match ty {
            LogType::U8 => LogValue::U8(v as u8),
            LogType::U16 => LogValue::U16(v as u16),
            LogType::U32 => LogValue::U32(v as u32),
            LogType::I8 => LogValue::I8(v as i8),
            LogType::I16 => LogValue::I16(v as i16),
            LogType::I32 => LogValue::I32(v as i32),
            LogType::F32 => LogValue::F32(v as f32),
            LogType::F16 => LogValue::F16(v as f32),
        }
    }

    fn param_u8(&self, group: &str, name: &str) -> u8 {
        self.param(group, name).map_or(0, |v| v.as_f64() as u8)
    }

    /// Matched stream (type 12), as crazyflie-firmware crtp_localization_service.c
    /// locSrvSendLighthouseAngleMatchedBs() does it for every decoded base station: a group
    /// closes only on time — the first angle after `maxTimeLhMtchStm` ms past the group's
    /// start sends it, if it has at least `minBsLhMtchStm` stations and ended less than
    /// 500 ms ago (`LH_MATCHED_STREAM_MAX_PENDING_TIME_MS`); a station already in the group
    /// is ignored, and a group holds at most 4 (`LH_MATCHED_STREAM_MAX_BS_COUNT`).
    fn matched_add(&mut self, slot: u8, t: Duration, angles: [[f32; 4]; 2]) {
        if t > self.matched_end {
            let min_bs = self.param_u8("locSrv", "minBsLhMtchStm") as usize;
            let age = t - self.matched_end;
            if !self.matched.is_empty() && self.matched.len() >= min_bs && age < Duration::from_millis(500) {
                self.matched_send();
            }
            self.matched.clear();
            self.matched_end = t + Duration::from_millis(self.param_u8("locSrv", "maxTimeLhMtchStm") as u64);
        }
        if self.matched.iter().any(|(s, _)| *s == slot) {
            return;
        }
        if self.matched.len() < 4 {
            self.matched.push((slot, angles));
        }
    }

    fn matched_send(&mut self) {
        let group = std::mem::take(&mut self.matched);
        let id = self.matched_group_id;
        self.matched_group_id = id.wrapping_add(1);
        for (slot, angles) in &group {
            let packet = MatchedAngleStreamPacket {
                angles: AngleStreamPacket::from_angles(*slot, *angles),
                group_id: id % 16,
                bs_count: group.len() as u8,
            };
            // Best effort (crtpSendPacket, not the blocking variant).
            if let Ok(p) = packet.to_packet() {
                self.best_effort(p);
            }
        }
        self.stats.matched_groups += 1;
        let remaining = self.param_u8("locSrv", "enLhMtchStm");
        if (1..=254).contains(&remaining) {
            let left = remaining - 1;
            if let Some(i) = self.params.iter().position(|p| p.group == "locSrv" && p.name == "enLhMtchStm") {
                self.params[i].value = Value::U8(left);
                if left == 0 {
                    // paramSetInt() tells the host: VALUE_UPDATED [0x01, id, value].
                    self.reply_built(ValueUpdated::new(i as u16, &Value::U8(0)).to_packet());
                }
            }
        }
    }

    /// Catch up with time: angle stream, log blocks, delayed replies.
    pub fn advance(&mut self, now: Duration) {
        if now < self.now {
            return;
        }
        self.apply_system_type(now);
        let streaming =
            self.opts.lighthouse_deck && self.param("locSrv", "enLhAngleStream").is_some_and(|v| v.as_f64() != 0.0);
        let period = Duration::from_secs_f64(1.0 / self.opts.stream_rate_hz);
        // Emit events in time order across base stations.
        while let Some((&slot, &t)) = self.next_angle.iter().min_by_key(|(_, &t)| t) {
            if t > now {
                break;
            }
            self.next_angle.insert(slot, t + period);
            self.now = t;
            let matched =
                self.opts.lighthouse_deck && self.param("locSrv", "enLhMtchStm").is_some_and(|v| v.as_f64() != 0.0);
            // The deck receives light whether or not anything is streamed.
            let received = self.receive(slot, t);
            if !(streaming || matched) || self.cal_ram.get(slot as usize).is_none_or(|c| c[CAL_VALID] == 0) {
                continue;
            }
            let exact = if received { self.exact_angles(slot, t) } else { None };
            if let Some(angles) = exact.and_then(|v| self.room_angles(v)) {
                if streaming {
                    self.stats.angles_generated += 1;
                    // crtp_localization_service.c locSrvSendLighthouseAngleSingleBs(): best effort.
                    self.best_effort(AngleStreamPacket::from_angles(slot, angles).to_packet());
                }
                if matched {
                    self.matched_add(slot, t, angles);
                }
            }
        }
        self.now = now;
        if let Some(d) = self.opts.ootx_delay.filter(|_| self.opts.lighthouse_deck) {
            let slots: Vec<u8> = self.opts.scene.slots().filter(|&s| s < self.opts.slots).collect();
            for s in slots {
                let seen = *self.light_since.entry(s).or_insert(now);
                let due = *self.ootx_next.entry(s).or_insert(seen + d);
                if now >= due && self.angles_at(s, now).is_some() {
                    self.ootx_next.insert(s, now + self.opts.ootx_period);
                    self.ootx_decoded(s);
                }
            }
        }
        let due: Vec<u8> =
            self.blocks.iter().filter(|(_, b)| b.period.is_some() && b.due <= now).map(|(&k, _)| k).collect();
        // log.c logRunBlock(): a block that fires while !crtpIsConnected() — no packet for
        // RADIO_ACTIVITY_TIMEOUT_MS (1000 ms, radiolink.c radiolinkIsConnected()) — resets
        // every block and flushes the CRTP queues.
        let silent =
            !self.on_usb && self.last_packet.is_none_or(|t| now.saturating_sub(t) >= Duration::from_millis(1000));
        if !due.is_empty() && silent {
            self.blocks.clear();
            self.tx.clear();
            return self.advance_persist(now);
        }
        for k in due {
            let (def, period, due) = {
                let b = &self.blocks[&k];
                (b.def.clone(), b.period.unwrap_or(Duration::from_millis(100)), b.due)
            };
            // Stamped with the firmware timer's tick (log.c logRunBlock() runs from a timer).
            let values: Vec<LogValue> = def.vars().iter().map(|v| self.log_value(v.id, v.ty)).collect();
            if let Ok(p) = def.encode_values(due.as_millis() as u32, &values).and_then(|d| d.to_packet()) {
                self.best_effort(p);
            }
            if let Some(b) = self.blocks.get_mut(&k) {
                while b.due <= now {
                    b.due += period;
                }
            }
        }
        self.advance_persist(now);
    }

    /// Persist replies that are due.
    fn advance_persist(&mut self, now: Duration) {
        let (ready, waiting): (Vec<_>, Vec<_>) =
            std::mem::take(&mut self.persist_due).into_iter().partition(|(t, _)| *t <= now);
        self.persist_due = waiting;
        for (_, r) in ready {
            self.reply(r.to_packet());
        }
    }

    /// Log blocks defined (running or not).
    pub fn log_blocks(&self) -> usize {
        self.blocks.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matched_groups_close_on_time_only_ignore_repeats_and_drop_stale_ones() {
        let mut cf = SimCrazyflie::new(CrazyflieOptions::default());
        assert!(cf.set_param_by_name("locSrv", "enLhMtchStm", Value::U8(255)));
        let (a, ms) = ([[0.1f32; 4]; 2], Duration::from_millis);
        cf.matched_add(0, ms(1), a); // opens a group ending at 26 ms
        cf.matched_add(0, ms(5), a); // the same station again: ignored, the group stays open
        cf.matched_add(1, ms(10), a);
        assert_eq!(cf.stats.matched_groups, 0);
        cf.matched_add(0, ms(30), a); // past the window: the group {0, 1} is sent
        assert_eq!((cf.stats.matched_groups, cf.tx_len()), (1, 2));
        cf.matched_add(1, ms(40), a); // {0, 1} again, ending at 55 ms …
        cf.matched_add(0, ms(700), a); // … but 645 ms old when it would be sent: dropped
        assert_eq!((cf.stats.matched_groups, cf.tx_len()), (1, 2));
    }
}
