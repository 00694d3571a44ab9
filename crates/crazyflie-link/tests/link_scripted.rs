//! Scripted-transport tests: the exact USB requests of the open/reset
//! sequence (radio spec §1.7), the settings cache, inline framing, timeouts.

use std::rc::Rc;
use std::time::Duration;

use lhgeo_crazyflie_link::connection::open_usb;
use lhgeo_crazyflie_link::radio::{Crazyradio, InlineMode, RadioConfig};
use lhgeo_crazyflie_link::transport::{DeviceInfo, ScriptedIn, UsbOp};
use lhgeo_crazyflie_link::{LinkError, ScriptedTransport, VirtualClock};

const E7: [u8; 5] = [0xE7; 5];

fn radio_info(bcd: u16) -> DeviceInfo {
    DeviceInfo { vendor_id: 0x1915, product_id: 0x7777, bcd_device: bcd, ..Default::default() }
}

fn co(r: u8, v: u16, d: &[u8]) -> UsbOp {
    UsbOp::ControlOut(r, v, 0, d.to_vec())
}

/// The configuration part of the sequence, common to both radios.
fn configure(channel: u16) -> Vec<UsbOp> {
    vec![
        co(0x24, 0, &[]),       // SET_RADIO_MODE 0: leave sniffer mode
        co(0x03, 2, &[]),       // SET_DATA_RATE 2M
        co(0x01, channel, &[]), // SET_RADIO_CHANNEL
        co(0x20, 0, &[]),       // SET_CONT_CARRIER off
        co(0x02, 0, &E7),       // SET_RADIO_ADDRESS
        co(0x04, 3, &[]),       // SET_RADIO_POWER 0 dBm
        co(0x06, 3, &[]),       // SET_RADIO_ARC 3
        co(0x05, 0xA0, &[]),    // SET_RADIO_ARD 32-byte ack
        co(0x10, 1, &[]),       // ACK_ENABLE
    ]
}

#[test]
fn crazyradio2_open_drains_configures_and_enables_inline_rssi() {
    let clock = VirtualClock::new();
    let t = Rc::new(ScriptedTransport::new(radio_info(0x0504)));
    // A stale ack left by a previous program, then silence through both drains, then the
    // "not sent" answer to the sync OUT on channel 101.
    t.push_bulk_in(ScriptedIn::Data(vec![0x01, 0xF3]));
    t.push_bulk_in(ScriptedIn::Pending);
    t.push_bulk_in(ScriptedIn::Pending);
    t.push_bulk_in(ScriptedIn::Data(vec![3, 0x04, 0x00]));
    let radio = clock.run(Crazyradio::open(t.clone(), clock.shared(), &RadioConfig::default())).unwrap();
    let mut want = vec![UsbOp::BulkIn(1, 64), UsbOp::BulkIn(1, 64), UsbOp::Abort];
    want.extend(configure(80));
    want.extend([co(0x23, 2, &[]), UsbOp::BulkIn(1, 64), UsbOp::Abort]);
    // 5.4 has sniffer mode: one inline OUT on channel 101 (0x65), read until its answer.
    want.extend([UsbOp::BulkOut(1, vec![9, 0x12, 0x65, 0xE7, 0xE7, 0xE7, 0xE7, 0xE7, 0xFF]), UsbOp::BulkIn(1, 64)]);
    assert_eq!(t.log(), want);
    assert_eq!(radio.inline_mode(), InlineMode::OnWithRssi);
    // Both drains waited 20 ms of virtual time.
    use lhgeo_crazyflie_link::Clock;
    assert_eq!(clock.now(), Duration::from_millis(40));
}

/// A Crazyradio 2.0 left sniffing by another program can still send a sniffed packet after
/// SET_RADIO_MODE 0 and after the drains (crazyradio2-firmware src/legacy_usb.c usb_thread():
/// the pass that handles the request still writes one from its sniffer queue). A short one
/// frames like an inline ack; without the sync it was taken as the first packet's ack.
#[test]
fn a_short_sniffed_packet_after_leaving_sniffer_mode_is_not_taken_for_an_ack() {
    let clock = VirtualClock::new();
    let t = Rc::new(ScriptedTransport::new(radio_info(0x0504)));
    t.push_bulk_in(ScriptedIn::Pending); // first drain: nothing
    t.push_bulk_in(ScriptedIn::Pending); // second drain: nothing yet
                                         // A sniffed null packet: [len 8, rssi 60, pipe 0, timestamp, 0xFF].
    t.push_bulk_in(ScriptedIn::Data(vec![8, 60, 0, 0x01, 0x02, 0x03, 0x04, 0xFF]));
    t.push_bulk_in(ScriptedIn::Data(vec![3, 0x04, 0x00])); // "not sent": the sync OUT's answer
    t.push_bulk_in(ScriptedIn::Data(vec![4, 0x11, 45, 0xF3])); // the first packet's ack
    let radio = clock.run(Crazyradio::open(t.clone(), clock.shared(), &RadioConfig::default())).unwrap();
    let ack = clock.run(radio.send_packet(&[0xFF])).unwrap();
    assert!(ack.received(), "{ack:?}");
    assert_eq!((ack.rssi_dbm, ack.status.retry, ack.payload), (Some(-45), 1, vec![0xF3]));
}

/// The same sync in legacy framing (a 2.0 at 1M): SET_RADIO_CHANNEL 101, one OUT, read up to
/// its `[0x00]`, then the channel back.
#[test]
fn the_sniffer_sync_in_legacy_framing_moves_to_channel_101_and_back() {
    let clock = VirtualClock::new();
    let t = Rc::new(ScriptedTransport::new(radio_info(0x0504)));
    t.push_bulk_in(ScriptedIn::Pending);
    t.push_bulk_in(ScriptedIn::Pending);
    t.push_bulk_in(ScriptedIn::Data(vec![8, 60, 0, 0x01, 0x02, 0x03, 0x04, 0xFF]));
    t.push_bulk_in(ScriptedIn::Data(vec![0x00]));
    let cfg = RadioConfig { datarate: lhgeo_crazyflie_link::proto::DataRate::Rate1M, ..Default::default() };
    let radio = clock.run(Crazyradio::open(t.clone(), clock.shared(), &cfg)).unwrap();
    assert_eq!(radio.inline_mode(), InlineMode::Off);
    let log = t.log();
    let tail = &log[log.len() - 5..];
    assert_eq!(
        tail,
        [
            co(0x01, 101, &[]),
            UsbOp::BulkOut(1, vec![0xFF]),
            UsbOp::BulkIn(1, 64),
            UsbOp::BulkIn(1, 64),
            co(0x01, 80, &[])
        ]
    );
}

#[test]
fn crazyradio_pa_stalls_are_ignored_and_legacy_mode_is_kept() {
    let clock = VirtualClock::new();
    let t = Rc::new(ScriptedTransport::new(radio_info(0x0053)));
    t.stall(0x24, None);
    t.stall(0x23, None);
    let cfg = RadioConfig { channel: 10, ..Default::default() };
    let radio = clock.run(Crazyradio::open(t.clone(), clock.shared(), &cfg)).unwrap();
    let mut want = vec![UsbOp::BulkIn(1, 64), UsbOp::Abort];
    want.extend(configure(10));
    want.extend([co(0x23, 2, &[]), co(0x23, 1, &[]), UsbOp::BulkIn(1, 64), UsbOp::Abort]);
    assert_eq!(t.log(), want);
    assert_eq!(radio.inline_mode(), InlineMode::Off);

    // Legacy transaction: OUT raw payload, IN [status, payload].
    t.clear_log();
    t.push_bulk_in(ScriptedIn::Data(vec![0x23, 0x2C, 0x01]));
    let ack = clock.run(radio.send_packet(&[0xFF])).unwrap();
    assert_eq!(t.log(), vec![UsbOp::BulkOut(1, vec![0xFF]), UsbOp::BulkIn(1, 64)]);
    assert!(ack.received() && ack.status.power_detector);
    assert_eq!((ack.status.retry, ack.payload), (2, vec![0x2C, 0x01]));

    // Settings cache: same channel → nothing; new channel → one request.
    t.clear_log();
    clock.run(radio.set_channel(10)).unwrap();
    clock.run(radio.set_channel(11)).unwrap();
    assert_eq!(t.log(), vec![co(0x01, 11, &[])]);
}

#[test]
fn inline_mode_1_fallback_carries_settings_in_every_packet() {
    let clock = VirtualClock::new();
    let t = Rc::new(ScriptedTransport::new(radio_info(0x0501)));
    t.stall(0x23, Some(2)); // firmware 5.1/5.2: no RSSI variant
    let radio = clock.run(Crazyradio::open(t.clone(), clock.shared(), &RadioConfig::default())).unwrap();
    assert_eq!(radio.inline_mode(), InlineMode::On);
    t.clear_log();
    clock.run(radio.set_channel(42)).unwrap(); // free in inline mode
    t.push_bulk_in(ScriptedIn::Data(vec![3, 0x01, 0xF3]));
    let ack = clock.run(radio.send_packet(&[0xFF])).unwrap();
    assert_eq!(
        t.log(),
        vec![UsbOp::BulkOut(1, vec![9, 0x12, 42, 0xE7, 0xE7, 0xE7, 0xE7, 0xE7, 0xFF]), UsbOp::BulkIn(1, 64)]
    );
    assert_eq!((ack.received(), ack.payload), (true, vec![0xF3]));
}

#[test]
fn a_bulk_in_that_never_completes_times_out_and_is_aborted() {
    let clock = VirtualClock::new();
    let t = Rc::new(ScriptedTransport::new(radio_info(0x0053)));
    let cfg = RadioConfig { try_inline: false, ..Default::default() };
    let radio = clock.run(Crazyradio::open(t.clone(), clock.shared(), &cfg)).unwrap();
    t.clear_log();
    let t0 = lhgeo_crazyflie_link::Clock::now(&clock);
    let r = clock.run(radio.send_packet(&[0xFF]));
    assert_eq!(r, Err(LinkError::TransferTimeout(cfg.transfer_timeout)));
    // The timed-out IN is aborted, then one more IN waits for the answer the dongle still
    // owes (none comes here) and is aborted too.
    assert_eq!(
        t.log(),
        vec![UsbOp::BulkOut(1, vec![0xFF]), UsbOp::BulkIn(1, 64), UsbOp::Abort, UsbOp::BulkIn(1, 64), UsbOp::Abort]
    );
    assert_eq!(lhgeo_crazyflie_link::Clock::now(&clock) - t0, cfg.transfer_timeout + cfg.late_answer_wait);
}

#[test]
fn wrong_or_too_old_devices_are_refused_before_any_request() {
    let clock = VirtualClock::new();
    let t = Rc::new(ScriptedTransport::new(DeviceInfo { vendor_id: 0x0483, product_id: 0x5740, ..Default::default() }));
    let r = clock.run(Crazyradio::open(t.clone(), clock.shared(), &RadioConfig::default()));
    assert!(matches!(r, Err(LinkError::WrongDevice { vendor_id: 0x0483, product_id: 0x5740, .. })));
    let old = Rc::new(ScriptedTransport::new(radio_info(0x0040)));
    let r = clock.run(Crazyradio::open(old.clone(), clock.shared(), &RadioConfig::default()));
    assert!(matches!(r, Err(LinkError::DongleTooOld(0x0040))));
    assert!(t.log().is_empty() && old.log().is_empty());
}

#[test]
fn usb_link_switches_crtp_to_usb_with_windex_1_and_only_for_bitcraze() {
    let clock = VirtualClock::new();
    let other = Rc::new(ScriptedTransport::new(DeviceInfo {
        vendor_id: 0x0483,
        product_id: 0x5740,
        manufacturer: "STMicroelectronics".into(),
        ..Default::default()
    }));
    assert!(matches!(clock.run(open_usb(other.clone(), clock.shared())), Err(LinkError::WrongDevice { .. })));
    assert!(other.log().is_empty());
    let t = Rc::new(ScriptedTransport::new(DeviceInfo {
        vendor_id: 0x0483,
        product_id: 0x5740,
        manufacturer: "Bitcraze AB".into(),
        ..Default::default()
    }));
    let parts = clock.run(open_usb(t.clone(), clock.shared())).unwrap();
    assert_eq!(t.log(), vec![UsbOp::ControlOut(0x01, 1, 1, vec![])]);
    drop(parts);
}
