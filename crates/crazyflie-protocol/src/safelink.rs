//! Safelink: the reliable, ordered radio link, as two pure state machines.
//!
//! Bits 3 ("up", host→Crazyflie) and 2 ("down", Crazyflie→host) of every CRTP header
//! are 1-bit sequence numbers:
//!
//! ```text
//! header:  p p p p U D c c
//! ```
//!
//! * Enable with the null packet `FF 05 01` (retry ≤ 10×) until an ack payload of exactly
//!   `FF 05 01` comes back; then the host starts at up = 0, down = 0 and the Crazyflie at
//!   up = 1, down = 1.
//! * Host, every transaction ([`SafelinkHost`]): stamp `(h & 0xF3) | up << 3 | down << 2`
//!   (a resend after a lost ack reuses the same bits: the state only changes on an ack);
//!   on ack `up ^= 1`; if the ack payload is non-empty and its bit 2 equals `down`, it is new:
//!   accept it and `down ^= 1`, else it is a repeat and is dropped. Null acks
//!   (`(b0 & 0xF3) == 0xF3`) toggle too, then are discarded.
//! * Crazyflie ([`SafelinkDevice`], for the simulator): an uplink packet is new if its bit 3
//!   differs from `curr_up` (then deliver, toggle); if its bit 2 differs from `curr_down`
//!   the host consumed the previous downlink packet: toggle, pop the next TX packet (or the
//!   empty ack `0xF3 | curr_down << 2`) and stamp `curr_down` into its bit 2; otherwise
//!   re-send the previous ack unchanged.
//!
//! Net effect: no uplink duplicates and no downlink loss when packets or acks are lost.

use crate::crtp::{is_null_header, CrtpPacket, HEADER_MASK, SAFELINK_DISABLE, SAFELINK_ENABLE};
use crate::error::{ProtocolError, Result};

/// Number of `FF 05 01` attempts before falling back to the unsafe link.
pub const ENABLE_ATTEMPTS: usize = 10;

const UP_BIT: u8 = 0x08;
const DOWN_BIT: u8 = 0x04;

/// `true` if an ack payload confirms the safelink enable request.
pub fn is_enable_ack(payload: &[u8]) -> bool {
    payload == SAFELINK_ENABLE
}

/// The enable handshake: send [`SAFELINK_ENABLE`] until the ack payload echoes it, at most
/// [`ENABLE_ATTEMPTS`] times.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SafelinkEnable {
    attempts: usize,
}

/// State of a [`SafelinkEnable`] handshake after an attempt.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EnableStep {
    /// Send [`SAFELINK_ENABLE`] again.
    Retry,
    /// Enabled: use [`SafelinkHost::new`].
    Enabled,
    /// No echo after [`ENABLE_ATTEMPTS`]: fall back to the unsafe link (very old nRF firmware).
    Unsupported,
}

impl SafelinkEnable {
    /// A new handshake.
    pub fn new() -> SafelinkEnable {
        SafelinkEnable::default()
    }

    /// The bytes to send for the next attempt.
    pub fn packet(&self) -> [u8; 3] {
        SAFELINK_ENABLE
    }

    /// Records the outcome of one attempt.
    pub fn on_ack(&mut self, received: bool, payload: &[u8]) -> EnableStep {
        self.attempts += 1;
        if received && is_enable_ack(payload) {
            EnableStep::Enabled
        } else if self.attempts >= ENABLE_ATTEMPTS {
            EnableStep::Unsupported
        } else {
            EnableStep::Retry
        }
    }
}

/// What one transaction delivered to the host.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Downlink {
    /// No ack: resend the same packet (the stamped bytes do not change).
    NotAcked,
    /// Acked with an empty payload (nothing to deliver).
    Empty,
    /// Acked with a repeat of an already accepted payload (dropped).
    Duplicate,
    /// Acked with a new null packet (an empty safelink ack; nothing to deliver).
    Null,
    /// Acked with a new CRTP packet (link bits stripped).
    Packet(CrtpPacket),
    /// Acked with a new payload that is not a valid CRTP packet (too long).
    Invalid(ProtocolError),
}

/// Host side of safelink.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SafelinkHost {
    up: bool,
    down: bool,
}

impl SafelinkHost {
    /// The state right after a successful enable handshake (up = 0, down = 0).
    pub fn new() -> SafelinkHost {
        SafelinkHost::default()
    }

    /// Current (up, down) bits.
    pub fn bits(&self) -> (bool, bool) {
        (self.up, self.down)
    }

    /// The header with the current sequence bits.
    pub fn stamp_header(&self, header: u8) -> u8 {
        (header & HEADER_MASK) | u8::from(self.up) << 3 | u8::from(self.down) << 2
    }

    /// Wire bytes of `packet` with the current sequence bits. Re-stamping after a lost
    /// ack yields the same bytes.
    pub fn stamp(&self, packet: &CrtpPacket) -> Vec<u8> {
        let mut v = packet.to_bytes();
        if let Some(h) = v.first_mut() {
            *h = self.stamp_header(*h);
        }
        v
    }

    /// Updates the state with the outcome of the transaction that sent the last stamped packet.
    pub fn on_ack(&mut self, received: bool, payload: &[u8]) -> Downlink {
        if !received {
            return Downlink::NotAcked;
        }
        self.up = !self.up;
        let Some(&h) = payload.first() else {
            return Downlink::Empty;
        };
        if (h & DOWN_BIT != 0) != self.down {
            return Downlink::Duplicate;
        }
        self.down = !self.down;
        if is_null_header(h) {
            return Downlink::Null;
        }
        match CrtpPacket::try_from(payload) {
            Ok(p) => Downlink::Packet(p),
            Err(e) => Downlink::Invalid(e),
        }
    }
}

/// What the Crazyflie radio does with one received packet.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeviceOutcome {
    /// A new packet to hand to the STM32 (link bits stripped), if any.
    pub uplink: Option<CrtpPacket>,
    /// The ack payload to send back.
    pub ack_payload: Vec<u8>,
}

/// Crazyflie (nRF51) side of safelink, for the simulator.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct SafelinkDevice {
    enabled: bool,
    curr_up: bool,
    curr_down: bool,
    last_ack: Vec<u8>,
}

impl SafelinkDevice {
    /// A Crazyflie with safelink off (the state at boot).
    pub fn new() -> SafelinkDevice {
        SafelinkDevice::default()
    }

    /// `true` once `FF 05 01` was received.
    pub fn is_enabled(&self) -> bool {
        self.enabled
    }

    /// Handles one received unicast packet. `pop_tx` is called at most once, when the
    /// next downlink packet may be sent. `Err` only for an empty packet.
    ///
    /// The control packets `FF 05 01` / `FF 05 00` are handled out of band: counters reset
    /// to 1/1 (enable) and the packet is echoed in the ack. Other null packets take part in
    /// the sequence but are never delivered.
    pub fn on_packet<F>(&mut self, packet: &[u8], pop_tx: F) -> Result<DeviceOutcome>
    where
        F: FnOnce() -> Option<CrtpPacket>,
    {
        let &h = packet.first().ok_or(ProtocolError::Truncated { what: "radio packet", expected: 1, got: 0 })?;
        if packet == SAFELINK_ENABLE || packet == SAFELINK_DISABLE {
            self.enabled = packet == SAFELINK_ENABLE;
            self.curr_up = true;
            self.curr_down = true;
            self.last_ack.clear();
            return Ok(DeviceOutcome { uplink: None, ack_payload: packet.to_vec() });
        }
        let deliver = |p: &[u8]| -> Option<CrtpPacket> {
            if is_null_header(h) {
                None
            } else {
                CrtpPacket::try_from(p).ok()
            }
        };
        if !self.enabled {
            let uplink = deliver(packet);
            let ack_payload = pop_tx().map(|p| p.to_bytes()).unwrap_or_default();
            return Ok(DeviceOutcome { uplink, ack_payload });
        }
        let mut uplink = None;
        if (h & UP_BIT != 0) != self.curr_up {
            self.curr_up = !self.curr_up;
            uplink = deliver(packet);
        }
        if (h & DOWN_BIT != 0) != self.curr_down {
            self.curr_down = !self.curr_down;
            let mut ack = pop_tx().map(|p| p.to_bytes()).unwrap_or_else(|| vec![HEADER_MASK]);
            if let Some(b) = ack.first_mut() {
                *b = (*b & HEADER_MASK) | u8::from(self.curr_down) << 2;
            }
            self.last_ack = ack;
        }
        Ok(DeviceOutcome { uplink, ack_payload: self.last_ack.clone() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::crtp::{Channel, Port};
    use std::collections::VecDeque;

    fn pkt(port: Port, data: &[u8]) -> CrtpPacket {
        CrtpPacket::new(port, Channel::C1, data.to_vec()).unwrap()
    }

    #[test]
    fn host_stamps_and_toggles() {
        let mut h = SafelinkHost::new();
        let p = pkt(Port::PARAM, &[1, 0]);
        assert_eq!(h.stamp(&p), vec![0x21, 1, 0]);
        assert_eq!(h.stamp(&CrtpPacket::null()), vec![0xF3]);
        // not acked: no change, resend is identical
        assert_eq!(h.on_ack(false, &[]), Downlink::NotAcked);
        assert_eq!(h.stamp(&p), vec![0x21, 1, 0]);
        // acked with the empty ack 0xF3 (down bit 0 == host down 0): new null, both toggle
        assert_eq!(h.on_ack(true, &[0xF3]), Downlink::Null);
        assert_eq!(h.bits(), (true, true));
        assert_eq!(h.stamp(&p), vec![0x2D, 1, 0]);
        // a repeat of the previous ack (bit 2 = 0 != down 1) is dropped, up still toggles
        assert_eq!(h.on_ack(true, &[0xF3]), Downlink::Duplicate);
        assert_eq!(h.bits(), (false, true));
        // new data packet with down bit 1; bits stripped on delivery
        assert_eq!(h.on_ack(true, &[0x25, 7, 0, 0]), Downlink::Packet(pkt(Port::PARAM, &[7, 0, 0])));
        assert_eq!(h.bits(), (true, false));
        assert_eq!(h.on_ack(true, &[]), Downlink::Empty);
        assert!(matches!(h.on_ack(true, &[0x20; 32]), Downlink::Invalid(_)));
    }

    #[test]
    fn enable_handshake() {
        let mut e = SafelinkEnable::new();
        assert_eq!(e.packet(), [0xFF, 0x05, 0x01]);
        assert_eq!(e.on_ack(false, &[]), EnableStep::Retry);
        assert_eq!(e.on_ack(true, &[0xF3]), EnableStep::Retry);
        assert_eq!(e.on_ack(true, &[0xFF, 0x05, 0x01]), EnableStep::Enabled);
        let mut e = SafelinkEnable::new();
        let steps: Vec<EnableStep> = (0..ENABLE_ATTEMPTS).map(|_| e.on_ack(true, &[0xF3])).collect();
        assert_eq!(steps.last(), Some(&EnableStep::Unsupported));
        assert!(steps[..ENABLE_ATTEMPTS - 1].iter().all(|s| *s == EnableStep::Retry));
    }

    #[test]
    fn device_enable_and_sequence() {
        let mut d = SafelinkDevice::new();
        let o = d.on_packet(&SAFELINK_ENABLE, || panic!("no pop on enable")).unwrap();
        assert_eq!(o.ack_payload, SAFELINK_ENABLE.to_vec());
        assert!(is_enable_ack(&o.ack_payload));
        assert!(d.is_enabled());
        // first host packet: up 0 down 0 => new uplink, pop downlink (empty => F3, bit2 = 0)
        let o = d.on_packet(&[0x21, 1, 0], || None).unwrap();
        assert_eq!(o.uplink, Some(pkt(Port::PARAM, &[1, 0])));
        assert_eq!(o.ack_payload, vec![0xF3]);
        // retransmission (ack lost): no uplink, same ack, no pop
        let o = d.on_packet(&[0x21, 1, 0], || panic!("must not pop")).unwrap();
        assert_eq!(o.uplink, None);
        assert_eq!(o.ack_payload, vec![0xF3]);
        // next poll: up 1 down 1 => pop a packet, stamped with down bit 1
        let o = d.on_packet(&[0xFF], || Some(pkt(Port::PARAM, &[9]))).unwrap();
        assert_eq!(o.uplink, None);
        assert_eq!(o.ack_payload, vec![0x25, 9]);
        assert!(d.on_packet(&[], || None).is_err());
    }

    #[test]
    fn device_without_safelink_delivers_everything() {
        let mut d = SafelinkDevice::new();
        let o = d.on_packet(&[0x21, 1, 0], || Some(pkt(Port::MEM, &[1]))).unwrap();
        assert_eq!(o.uplink, Some(pkt(Port::PARAM, &[1, 0])));
        assert_eq!(o.ack_payload, vec![0x41, 1]);
        let o = d.on_packet(&[0x21, 1, 0], || None).unwrap();
        assert!(o.uplink.is_some());
        assert!(o.ack_payload.is_empty());
        let o = d.on_packet(&[0xFF], || None).unwrap();
        assert!(o.uplink.is_none());
    }

    /// Runs host and device over a lossy channel; `loss` yields (drop packet, drop ack).
    pub(crate) fn exchange(
        loss: &[(bool, bool)],
    ) -> (Vec<CrtpPacket>, Vec<CrtpPacket>, Vec<CrtpPacket>, Vec<CrtpPacket>) {
        let up_sent: Vec<CrtpPacket> = (0..20u8).map(|i| pkt(Port::PARAM, &[i])).collect();
        let down_sent: Vec<CrtpPacket> = (0..20u8).map(|i| pkt(Port::LOG, &[i, 0xAA])).collect();
        let mut up_queue: VecDeque<CrtpPacket> = up_sent.iter().cloned().collect();
        let mut down_queue: VecDeque<CrtpPacket> = down_sent.iter().cloned().collect();
        let (mut up_recv, mut down_recv) = (Vec::new(), Vec::new());
        let mut host = SafelinkHost::new();
        let mut dev = SafelinkDevice::new();
        dev.on_packet(&SAFELINK_ENABLE, || None).unwrap();
        let mut losses = loss.iter().copied().chain(std::iter::repeat((false, false)));
        for _ in 0..(loss.len() + 200) {
            let current = up_queue.front().cloned().unwrap_or_else(CrtpPacket::null);
            let bytes = host.stamp(&current);
            let (drop_pkt, drop_ack) = losses.next().unwrap_or((false, false));
            let mut received = false;
            let mut payload = Vec::new();
            if !drop_pkt {
                let o = dev.on_packet(&bytes, || down_queue.pop_front()).unwrap();
                up_recv.extend(o.uplink);
                if !drop_ack {
                    received = true;
                    payload = o.ack_payload;
                }
            }
            if received && !current.is_null() {
                up_queue.pop_front();
            }
            if let Downlink::Packet(p) = host.on_ack(received, &payload) {
                down_recv.push(p);
            }
        }
        (up_sent, up_recv, down_sent, down_recv)
    }

    proptest::proptest! {
        #[test]
        fn any_loss_pattern_is_exactly_once_in_order(pattern in proptest::collection::vec((proptest::bool::weighted(0.3), proptest::bool::weighted(0.3)), 0..200)) {
            let (us, ur, ds, dr) = exchange(&pattern);
            proptest::prop_assert_eq!(us, ur);
            proptest::prop_assert_eq!(ds, dr);
        }
    }

    #[test]
    fn lossy_link_is_exactly_once_in_order() {
        let pattern: Vec<(bool, bool)> = (0..300u32).map(|i| (i % 7 == 3, i % 5 == 1)).collect();
        let (us, ur, ds, dr) = exchange(&pattern);
        assert_eq!(us, ur);
        assert_eq!(ds, dr);
    }
}
