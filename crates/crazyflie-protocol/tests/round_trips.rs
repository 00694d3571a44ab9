//! Encode → decode round trips over generated values, for every codec pair.

use lhgeo_crazyflie_protocol::crtp::{Channel, CrtpPacket, Port};
use lhgeo_crazyflie_protocol::lighthouse::{BsCalibration, BsGeometry, CalibSweep};
use lhgeo_crazyflie_protocol::localization::{
    f16_to_f32, f32_to_f16_firmware, AngleStreamPacket, LocPacket, MatchedAngleStreamPacket, PersistReply, SweepDiffs,
};
use lhgeo_crazyflie_protocol::log::{LogControl, LogData, LogType, LogVar};
use lhgeo_crazyflie_protocol::mem::{
    read_chunks, write_chunks, MemCount, MemInfo, MemReply, MemRequest, ReadReply, WriteReply,
};
use lhgeo_crazyflie_protocol::param::{
    ParamItemType, ParamTocItem, ParamType, ParamValue, SetByName, SetByNameReply, TocReply,
};
use lhgeo_crazyflie_protocol::usb::{Ack, AckStatus, DataRate, InlineMode, InlineSettings, RadioAddress, RadioChannel};
use proptest::prelude::*;

fn name() -> impl Strategy<Value = String> {
    "[a-zA-Z][a-zA-Z0-9_]{0,10}"
}

fn f32_bits() -> impl Strategy<Value = f32> {
    any::<u32>().prop_map(f32::from_bits)
}

proptest! {
    #[test]
    fn crtp_packet(port in 0u8..16, ch in 0u8..4, data in prop::collection::vec(any::<u8>(), 0..=30), link in 0u8..4) {
        let built = CrtpPacket::new(Port::new(port).unwrap(), Channel::new(ch).unwrap(), data.clone());
        if port == 15 && ch == 3 && !data.is_empty() {
            prop_assert!(built.is_err()); // nRF51 side-channel commands are not buildable
            return Ok(());
        }
        let p = built.unwrap();
        let mut bytes = p.to_bytes();
        prop_assert_eq!(CrtpPacket::try_from(&bytes[..]).unwrap(), p.clone());
        bytes[0] |= link << 2; // link bits never reach the packet
        prop_assert_eq!(CrtpPacket::try_from(&bytes[..]).unwrap(), p);
    }

    #[test]
    fn ack_legacy_and_inline(received: bool, pd: bool, retry in 0u8..16, rssi in 0u8..=255, payload in prop::collection::vec(any::<u8>(), 0..=32)) {
        let status = AckStatus { received, power_detector: pd, invalid_settings: false, retry };
        prop_assert_eq!(AckStatus::from_byte(status.to_byte()), status);
        let ack = Ack { status, rssi_dbm: None, payload: payload.clone() };
        if received {
            prop_assert_eq!(Ack::decode_legacy(&ack.encode_legacy().unwrap()).unwrap(), ack.clone());
        }
        prop_assert_eq!(Ack::decode_inline(&ack.encode_inline(InlineMode::On).unwrap(), InlineMode::On).unwrap(), ack.clone());
        let with_rssi = Ack { rssi_dbm: received.then_some(-i16::from(rssi)), ..ack };
        let enc = with_rssi.encode_inline(InlineMode::OnWithRssi).unwrap();
        prop_assert_eq!(Ack::decode_inline(&enc, InlineMode::OnWithRssi).unwrap(), with_rssi);
    }

    #[test]
    fn inline_out(rate in 0u16..3, ack: bool, ch in 0u8..=125, addr: [u8; 5], payload in prop::collection::vec(any::<u8>(), 0..=32)) {
        let s = InlineSettings {
            datarate: DataRate::try_from(rate).unwrap(),
            ack_enable: ack,
            channel: RadioChannel::new(ch).unwrap(),
            address: RadioAddress(addr),
        };
        let out = s.encode_out(&payload).unwrap();
        let (s2, p2) = InlineSettings::decode_out(&out).unwrap();
        prop_assert_eq!(s2, s);
        prop_assert_eq!(p2, &payload[..]);
        prop_assert_eq!(RadioAddress::from_hex(&RadioAddress(addr).to_hex()).unwrap(), RadioAddress(addr));
    }

    #[test]
    fn mem_requests_and_replies(count in 1u8..=255, id_seed: u8, addr: u32, len in 1u32..200, status: u8, data in prop::collection::vec(any::<u8>(), 0..=24), serial in prop::collection::vec(any::<u8>(), 8..=12)) {
        let c = MemCount::new(count);
        let id = c.id(id_seed % count).unwrap();
        let addr = addr / 2;
        for r in read_chunks(id, addr, len).unwrap() {
            prop_assert_eq!(MemRequest::decode(&r.to_packet(), c).unwrap(), r);
        }
        let wdata: Vec<u8> = (0..len).map(|i| i as u8).collect();
        let chunks = write_chunks(id, addr, &wdata).unwrap();
        let mut joined = Vec::new();
        let mut next = addr;
        for r in &chunks {
            prop_assert_eq!(&MemRequest::decode(&r.to_packet(), c).unwrap(), r);
            if let MemRequest::Write { addr: a, data, .. } = r {
                prop_assert_eq!(*a, next);
                next += data.as_bytes().len() as u32;
                joined.extend_from_slice(data.as_bytes());
            }
        }
        prop_assert_eq!(joined, wdata);
        for reply in [
            MemReply::Count(c),
            MemReply::Info(MemInfo { id: id.get(), type_code: status, size: addr, serial }),
            MemReply::Read(ReadReply { id: id.get(), addr, status: 0, data }),
            MemReply::Write(WriteReply { id: id.get(), addr, status }),
        ] {
            prop_assert_eq!(MemReply::decode(&reply.to_packet().unwrap()).unwrap(), reply);
        }
    }

    #[test]
    fn lighthouse_records(o in prop::array::uniform3(f32_bits()), r in prop::array::uniform9(f32_bits()), c in prop::array::uniform14(f32_bits()), uid: u32, valid: bool) {
        let g = BsGeometry { origin: o, rotation: [[r[0], r[1], r[2]], [r[3], r[4], r[5]], [r[6], r[7], r[8]]], valid };
        let b = g.to_bytes();
        prop_assert_eq!(BsGeometry::try_from(&b[..]).unwrap().to_bytes(), b);
        let sweep = |k: usize| CalibSweep { phase: c[k], tilt: c[k + 1], curve: c[k + 2], gibmag: c[k + 3], gibphase: c[k + 4], ogeemag: c[k + 5], ogeephase: c[k + 6] };
        let cal = BsCalibration { sweeps: [sweep(0), sweep(7)], uid, valid };
        let b = cal.to_bytes();
        prop_assert_eq!(BsCalibration::try_from(&b[..]).unwrap().to_bytes(), b);
        prop_assert_eq!(b[60], u8::from(valid));
    }

    #[test]
    fn angle_streams(bs: u8, a0: [f32; 2], diffs: [u16; 6], group in 0u8..16, count in 0u8..16) {
        let p = AngleStreamPacket {
            base_station: bs,
            sweeps: [
                SweepDiffs { angle0: a0[0], diffs: [diffs[0], diffs[1], diffs[2]] },
                SweepDiffs { angle0: a0[1], diffs: [diffs[3], diffs[4], diffs[5]] },
            ],
        };
        let enc = p.encode();
        prop_assert_eq!(enc.len(), AngleStreamPacket::SIZE);
        prop_assert_eq!(AngleStreamPacket::decode(&enc).unwrap().encode(), enc.clone());
        let m = MatchedAngleStreamPacket { angles: p, group_id: group, bs_count: count };
        let enc = m.encode().unwrap();
        prop_assert_eq!(enc.len(), MatchedAngleStreamPacket::SIZE);
        prop_assert_eq!(MatchedAngleStreamPacket::decode(&enc).unwrap().encode().unwrap(), enc.clone());
        prop_assert!(matches!(LocPacket::decode(&enc).unwrap(), LocPacket::MatchedAngleStream(_)));
    }

    #[test]
    fn angles_from_firmware_encoder(bs: u8, base in -3.0f32..3.0, d in prop::array::uniform6(-0.5f32..0.5)) {
        let angles = [[base, base - d[0], base - d[1], base - d[2]], [base, base - d[3], base - d[4], base - d[5]]];
        let back = AngleStreamPacket::decode(&AngleStreamPacket::from_angles(bs, angles).encode()).unwrap().angles();
        for s in 0..2 {
            for k in 0..4 {
                // fp16 relative precision 2^-11 on |d| <= 0.5, flush below 2^-15
                prop_assert!((back[s][k] - angles[s][k]).abs() <= 2.5e-4 + 1e-6 * base.abs(), "{:?} {:?}", back, angles);
            }
        }
    }

    #[test]
    fn fp16_normals(h in 0x0400u16..0x7C00, neg: bool) {
        let h = h | if neg { 0x8000 } else { 0 };
        prop_assert_eq!(f32_to_f16_firmware(f16_to_f32(h)), h);
    }

    #[test]
    fn persist_reply(result: u8) {
        let r = PersistReply { result };
        prop_assert_eq!(PersistReply::decode(&r.encode()).unwrap(), r);
    }

    #[test]
    fn param_values(raw in prop::collection::vec(any::<u8>(), 8), ty_code in prop::sample::select(vec![0u8, 1, 2, 3, 6, 7, 8, 9, 10, 11])) {
        let ty = ParamType::from_code(ty_code).unwrap();
        let b = &raw[..ty.size()];
        let v = ParamValue::from_le_bytes(ty, b).unwrap();
        prop_assert_eq!(v.to_le_bytes(), b.to_vec());
    }

    #[test]
    fn param_toc_item_and_set_by_name(id: u16, ty_code in prop::sample::select(vec![0u8, 1, 2, 5, 6, 8, 9, 10]), flags in 0u8..8, g in name(), n in name(), x: u8) {
        let item_type = ParamItemType::from_byte(ty_code | flags << 4).unwrap();
        let item = ParamTocItem { id, item_type, group: g.clone(), name: n.clone() };
        let r = TocReply::Item(item);
        prop_assert_eq!(TocReply::decode(&r.encode().unwrap()).unwrap(), r);
        if let Ok(s) = SetByName::new(&g, &n, ParamValue::U8(x)) {
            prop_assert_eq!(SetByName::decode(&s.encode()).unwrap(), s.clone());
            let reply = SetByNameReply { group: g, name: n, result: x };
            let back = SetByNameReply::decode(&reply.encode().unwrap()).unwrap();
            prop_assert!(s.is_answered_by(&back));
            prop_assert_eq!(back, reply);
        }
    }

    #[test]
    fn log_control_and_data(block: u8, ids in prop::collection::vec((any::<u16>(), 1u8..9), 1..=9), period: u16, ts in 0u32..0x0100_0000, values in prop::collection::vec(any::<u8>(), 0..=26)) {
        let vars: Vec<LogVar> = ids.iter().map(|&(id, t)| LogVar { id, ty: LogType::from_code(t).unwrap() }).collect();
        for c in [
            LogControl::CreateBlock { block, vars: vars.clone() },
            LogControl::AppendBlock { block, vars },
            LogControl::StartBlock { block, period_ms: period },
            LogControl::StopBlock { block },
            LogControl::DeleteBlock { block },
            LogControl::Reset,
        ] {
            prop_assert_eq!(LogControl::decode(&c.encode().unwrap()).unwrap(), c);
        }
        let d = LogData { block, timestamp_ms: ts, values };
        prop_assert_eq!(LogData::decode(&d.encode()).unwrap(), d);
    }
}
