//! Every decoder of received bytes, fed arbitrary input: it may return `Err`, never panic.

use lhgeo_crazyflie_protocol::crtp::platform::{VersionCommand, VersionReply};
use lhgeo_crazyflie_protocol::crtp::{Channel, CrtpPacket, Port};
use lhgeo_crazyflie_protocol::lighthouse::{BsCalibration, BsGeometry, LighthouseLayout, SystemType};
use lhgeo_crazyflie_protocol::localization::{
    f16_to_f32, f32_to_f16_firmware, AngleStreamPacket, LocPacket, MatchedAngleStreamPacket, PersistReply,
    PersistRequest,
};
use lhgeo_crazyflie_protocol::log::{
    LighthouseStatus, LogBlock, LogControl, LogControlReply, LogData, LogTocReply, LogType, LogValue, LogVar,
};
use lhgeo_crazyflie_protocol::mem::{MemCount, MemReply, MemRequest};
use lhgeo_crazyflie_protocol::param::{
    decode_read_request, MiscReply, ParamItemType, ParamToc, ParamType, ParamValue, ParamWrite, ReadReply, SetByName,
    SetByNameReply, TocReply, TocRequest, ValueUpdated,
};
use lhgeo_crazyflie_protocol::safelink::{SafelinkDevice, SafelinkHost};
use lhgeo_crazyflie_protocol::usb::{
    decode_scan_channels, Ack, ControlOut, CrazyflieUsbRequest, InlineMode, InlineSettings, RadioCommand, RadioKind,
};
use proptest::prelude::*;

const PARAM_TYPES: [ParamType; 11] = [
    ParamType::I8,
    ParamType::I16,
    ParamType::I32,
    ParamType::I64,
    ParamType::F16,
    ParamType::F32,
    ParamType::F64,
    ParamType::U8,
    ParamType::U16,
    ParamType::U32,
    ParamType::U64,
];

fn bytes() -> impl Strategy<Value = Vec<u8>> {
    prop::collection::vec(any::<u8>(), 0..70)
}

/// Arbitrary bytes that often start with a plausible command/type byte.
fn biased_bytes() -> impl Strategy<Value = Vec<u8>> {
    (prop::sample::select(vec![0u8, 1, 2, 3, 4, 5, 6, 7, 8, 10, 11, 12]), bytes()).prop_map(|(b, mut v)| {
        v.insert(0, b);
        v
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn crtp_and_platform(data in bytes()) {
        if let Ok(p) = CrtpPacket::try_from(&data[..]) {
            let _ = lhgeo_crazyflie_protocol::incoming::Incoming::decode(&p);
        }
        let _ = VersionReply::decode(&data);
        let _ = VersionCommand::decode_request(&data);
    }

    #[test]
    fn usb(data in bytes(), request: u8, value: u16, index: u16, bcd: u16) {
        let _ = Ack::decode_legacy(&data);
        let _ = Ack::decode_inline(&data, InlineMode::On);
        let _ = Ack::decode_inline(&data, InlineMode::OnWithRssi);
        let _ = Ack::decode_inline(&data, InlineMode::Off);
        let _ = InlineSettings::decode_out(&data);
        let _ = decode_scan_channels(&data);
        let c = ControlOut { request, value, index, data: data.clone() };
        let kind = RadioKind::from_descriptors(None, bcd);
        let _ = kind.cr2_version();
        let _ = RadioCommand::decode(&c, kind);
        let _ = RadioCommand::decode(&c, RadioKind::Pa { bcd_device: bcd });
        let _ = RadioCommand::decode(&c, RadioKind::Cr2 { bcd_device: bcd });
        let _ = CrazyflieUsbRequest::decode(&c);
    }

    #[test]
    fn safelink(steps in prop::collection::vec((bytes(), any::<bool>()), 0..20)) {
        let mut host = SafelinkHost::new();
        let mut dev = SafelinkDevice::new();
        for (data, acked) in &steps {
            let _ = host.on_ack(*acked, data);
            let _ = dev.on_packet(data, || CrtpPacket::try_from(&data[..]).ok());
        }
    }

    #[test]
    fn mem(data in biased_bytes(), ch in 0u8..4, count: u8) {
        let Ok(p) = CrtpPacket::new(Port::MEM, Channel::new(ch).unwrap(), data.iter().copied().take(30).collect()) else {
            return Ok(());
        };
        let _ = MemRequest::decode(&p, MemCount::new(count));
        if let Ok(r) = MemReply::decode(&p) {
            let _ = r.to_packet();
            if let Ok(id) = MemCount::new(count).id(data[0]) {
                let mut rt = lhgeo_crazyflie_protocol::mem::ReadTransfer::new(id, 0, 30).unwrap();
                let _ = rt.on_reply(&r);
                let mut wt = lhgeo_crazyflie_protocol::mem::WriteTransfer::new(id, 0, &[0; 30]).unwrap();
                let _ = wt.on_reply(&r);
            }
        }
        let other = CrtpPacket::new(Port::LOG, Channel::C1, p.data().to_vec()).unwrap();
        let _ = MemRequest::decode(&other, MemCount::new(count));
        let _ = MemReply::decode(&other);
    }

    #[test]
    fn lighthouse_records(data in bytes(), size: u32, b: u8) {
        let _ = BsGeometry::try_from(&data[..]);
        let _ = BsCalibration::try_from(&data[..]);
        if let Ok(l) = LighthouseLayout::from_mem_size(size) {
            let _ = l.slot(b);
            let _ = PersistRequest::new(u16::from(b) << 8, u16::from(b), l);
        }
        let _ = SystemType::try_from(b);
    }

    #[test]
    fn localization(data in biased_bytes(), h: u16, x: f32) {
        let _ = AngleStreamPacket::decode(&data);
        let _ = MatchedAngleStreamPacket::decode(&data);
        let _ = PersistRequest::decode(&data);
        let _ = PersistReply::decode(&data);
        let _ = LocPacket::decode(&data);
        if let Ok(p) = CrtpPacket::new(Port::LOCALIZATION, Channel::C1, data.iter().copied().take(30).collect()) {
            let _ = LocPacket::from_packet(&p);
        }
        let _ = f16_to_f32(h);
        let _ = f32_to_f16_firmware(x);
    }

    #[test]
    fn param(data in biased_bytes(), ty_idx in 0usize..11, b: u8) {
        let ty = PARAM_TYPES[ty_idx];
        let _ = ParamItemType::from_byte(b);
        let _ = ParamType::from_code(b);
        let _ = TocRequest::decode(&data);
        if let Ok(r) = TocReply::decode(&data) {
            let mut d = lhgeo_crazyflie_protocol::param::ParamTocDownload::new();
            let _ = d.on_reply(&r);
            let _ = d.on_reply(&r);
        }
        let _ = ParamValue::from_le_bytes(ty, &data);
        let _ = decode_read_request(&data);
        if let Ok(r) = ReadReply::decode(&data) {
            let _ = r.value(ty);
        }
        if let Ok(w) = ParamWrite::decode(&data) {
            let _ = w.value(ty);
            let _ = w.decode_reply(&data[1..]);
        }
        let _ = SetByName::decode(&data);
        let _ = SetByNameReply::decode(&data);
        let _ = ValueUpdated::decode(&data);
        if let Ok(MiscReply::Id(r)) = MiscReply::decode(&data) {
            let _ = r.result();
            let _ = r.extended_type();
            let _ = r.default_value(ty);
            let _ = r.persistent_state(ty);
        }
        let _ = lhgeo_crazyflie_protocol::param::MiscRequest::decode(&data);
        let mut cache = vec![1u8];
        cache.extend(&data);
        let _ = ParamToc::from_cache_bytes(&cache);
        let _ = ParamToc::from_cache_bytes(&data);
        let _ = ParamValue::parse(ty, &String::from_utf8_lossy(&data));
    }

    #[test]
    fn log(data in biased_bytes(), types in prop::collection::vec(1u8..9, 1..9)) {
        if let Ok(r) = LogTocReply::decode(&data) {
            let mut d = lhgeo_crazyflie_protocol::log::LogTocDownload::new();
            let _ = d.on_reply(&r);
            let _ = d.on_reply(&r);
        }
        let _ = lhgeo_crazyflie_protocol::log::LogToc::from_cache_bytes(&data);
        let _ = LogControl::decode(&data);
        let _ = LogControlReply::decode(&data);
        if let Ok(d) = LogData::decode(&data) {
            let vars: Vec<LogVar> =
                types.iter().map(|&t| LogVar { id: 0, ty: LogType::from_code(t).unwrap() }).collect();
            if let Ok(block) = LogBlock::new(d.block, vars) {
                if let Ok(values) = block.decode_values(&d) {
                    let _ = LighthouseStatus::from_values(&values);
                    let _ = values.iter().map(LogValue::as_f64).sum::<f64>();
                }
            }
        }
    }
}
