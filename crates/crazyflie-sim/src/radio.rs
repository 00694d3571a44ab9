//! Simulated Crazyradio PA / 2.0 at the USB level (radio spec §1, §10.2),
//! implementing [`UsbTransport`], with the simulated Crazyflies "in the air".

use std::cell::RefCell;
use std::collections::VecDeque;
use std::rc::Rc;
use std::task::{Poll, Waker};
use std::time::Duration;

use futures::future::LocalBoxFuture;
use futures::FutureExt;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::crazyflie::SimCrazyflie;
use lhgeo_crazyflie_link::clock::SharedClock;
use lhgeo_crazyflie_protocol::crtp::{Channel, CrtpPacket, Port, MAX_PAYLOAD, NULL_PACKET};
use lhgeo_crazyflie_protocol::usb::{
    Ack as ProtoAck, AckStatus, Arc, Ard, ControlOut, DataRate, InlineMode, InlineSettings, Power, RadioAddress,
    RadioChannel, RadioCommand, RadioKind, RadioMode, RadioRequest, SnifferPacket, CRAZYRADIO_PID, CRAZYRADIO_VID,
};

use lhgeo_crazyflie_link::transport::{DeviceInfo, TransportError, UsbOp, UsbTransport};

/// Which dongle to imitate.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RadioPersonality {
    /// Crazyradio PA, firmware 0.53: no inline mode, STALLs 0x23/0x24.
    Pa,
    /// Crazyradio 2.0, firmware 5.4: inline modes 1–2, radio mode, 0–100 channels, no 250K.
    Radio2,
}

/// bcdDevice of the simulated PA: firmware 0.53.
pub const PA_BCD_DEVICE: u16 = 0x0053;
/// bcdDevice of the simulated Crazyradio 2.0: firmware 5.4.
pub const RADIO2_BCD_DEVICE: u16 = 0x0504;

/// Faults and timing of the simulated radio link.
///
/// Losses apply per **transaction**, after the dongle's own ARC retries (as
/// the Crazyradio 2.0's SET_PACKET_LOSS_SIMULATION does), so every loss is
/// visible to the host: an uplink loss means the Crazyflie never saw the
/// packet, an ack loss means it processed the packet but the host got no ack.
/// Both draw from one seeded ChaCha8 RNG, so runs are reproducible.
#[derive(Clone, Debug, PartialEq)]
pub struct LinkFaults {
    /// Probability a transaction's packet never reaches the Crazyflie.
    pub uplink_loss: f64,
    /// Probability the Crazyflie got it but the ack is lost.
    pub ack_loss: f64,
    /// Virtual time each bulk transfer takes (an OUT+IN transaction takes twice this).
    pub transfer_time: Duration,
    /// Accumulate transfer time and only sleep once it reaches this much
    /// (0 = sleep every transfer). With a real browser clock, whose
    /// `setTimeout` is clamped to ≈ 4 ms, use ≈ 4 ms so the simulated link
    /// still runs at its nominal rate and the page stays responsive.
    pub min_sleep: Duration,
    /// IN packets waiting at open (left over by "a previous program").
    pub stale_in: Vec<Vec<u8>>,
    /// Start in sniffer mode (floods IN until SET_RADIO_MODE 0).
    pub start_in_sniffer_mode: bool,
    /// The IN answers of these bulk OUT transactions (1-based count since the dongle was
    /// created) arrive this much later. The dongle still answers every OUT, in order: the
    /// 2.0's radio thread can stall up to 200 ms per packet when its radio state machine is
    /// stuck (crazyradio2-firmware src/esb.c esb_send_packet(), the 200 ms k_sem_take), and
    /// it writes the IN after that (src/legacy_usb.c radio thread); so does the PA
    /// (crazyradio-firmware firmware/src/main.c main loop).
    pub late_answers: Vec<(u64, Duration)>,
    /// The dongle takes OUT transfers but never answers with an IN (a hung dongle).
    pub silent: bool,
    /// RNG seed.
    pub seed: u64,
}

impl Default for LinkFaults {
    fn default() -> Self {
        LinkFaults {
            uplink_loss: 0.0,
            ack_loss: 0.0,
            transfer_time: Duration::from_micros(400),
            min_sleep: Duration::ZERO,
            stale_in: Vec::new(),
            start_in_sniffer_mode: false,
            late_answers: Vec::new(),
            silent: false,
            seed: 7,
        }
    }
}

/// Counters of the simulated dongle.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RadioStats {
    /// Bulk OUT transactions.
    pub transactions: u64,
    /// Packets lost on the way up.
    pub uplink_lost: u64,
    /// Acks lost on the way down.
    pub acks_lost: u64,
    /// Control requests received.
    pub control_requests: u64,
}

#[derive(Clone, Debug)]
struct Dongle {
    channel: u8,
    /// The data-rate setting as the firmware stores it (0/1/2).
    datarate: u8,
    /// The rate the radio really transmits at (wire value 0/1/2). The PA always
    /// follows `datarate`; the 2.0 does not in inline mode (see `transaction`).
    air_rate: u8,
    address: [u8; 5],
    power: Power,
    arc: Arc,
    ard: Ard,
    ack: bool,
    carrier: bool,
    inline: u8,
    sniffer: bool,
}

impl Default for Dongle {
    /// Power-on settings, the same on both dongles: the codec's defaults.
    fn default() -> Self {
        Dongle {
            channel: RadioChannel::DONGLE_DEFAULT.get(),
            datarate: DataRate::default() as u8,
            air_rate: DataRate::default() as u8,
            address: RadioAddress::DEFAULT.0,
            power: Power::default(),
            arc: Arc::default(),
            ard: Ard::default(),
            ack: true,
            carrier: false,
            inline: 0,
            sniffer: false,
        }
    }
}

struct State {
    personality: RadioPersonality,
    dongle: Dongle,
    faults: LinkFaults,
    rng: ChaCha8Rng,
    /// IN answers and when they become readable.
    in_queue: VecDeque<(Duration, Vec<u8>)>,
    in_waker: Option<Waker>,
    abort_gen: u64,
    connected: bool,
    sleep_debt: Duration,
    stats: RadioStats,
    log: Vec<UsbOp>,
    crazyflies: Vec<Rc<RefCell<SimCrazyflie>>>,
}

/// A simulated Crazyradio. Clone shares the device.
#[derive(Clone)]
pub struct SimCrazyradio {
    state: Rc<RefCell<State>>,
    clock: SharedClock,
}

impl SimCrazyradio {
    /// A dongle with power-on defaults, hearing `crazyflies`.
    pub fn new(
        clock: SharedClock,
        personality: RadioPersonality,
        faults: LinkFaults,
        crazyflies: Vec<Rc<RefCell<SimCrazyflie>>>,
    ) -> Self {
        let dongle = Dongle { sniffer: faults.start_in_sniffer_mode, ..Default::default() };
        let state = State {
            personality,
            dongle,
            rng: ChaCha8Rng::seed_from_u64(faults.seed),
            in_queue: faults.stale_in.iter().map(|d| (Duration::ZERO, d.clone())).collect(),
            faults,
            in_waker: None,
            abort_gen: 0,
            connected: true,
            sleep_debt: Duration::ZERO,
            stats: RadioStats::default(),
            log: Vec::new(),
            crazyflies,
        };
        SimCrazyradio { state: Rc::new(RefCell::new(state)), clock }
    }
    /// Change loss probabilities on the fly.
    pub fn set_loss(&self, uplink: f64, ack: f64) {
        let mut s = self.state.borrow_mut();
        s.faults.uplink_loss = uplink;
        s.faults.ack_loss = ack;
    }
    /// Pull the dongle out: every operation fails with `Disconnected`.
    pub fn unplug(&self) {
        let mut s = self.state.borrow_mut();
        s.connected = false;
        if let Some(w) = s.in_waker.take() {
            w.wake();
        }
    }
    /// Plug it back in: power-on defaults, nothing pending.
    pub fn replug(&self) {
        let mut s = self.state.borrow_mut();
        s.connected = true;
        s.dongle = Dongle::default();
        s.in_queue.clear();
    }
    /// One more Crazyflie in range. A real dongle reaches whichever Crazyflie listens on
    /// the channel, data rate and address it is set to (crazyflie2-nrf-firmware src/esb.c
    /// accepts only packets for its configured address and channel); `transaction` picks
    /// the one whose options match, so several at different addresses or channels share a
    /// dongle as a swarm does.
    pub fn add_crazyflie(&self, crazyflie: Rc<RefCell<SimCrazyflie>>) {
        self.state.borrow_mut().crazyflies.push(crazyflie);
    }
    /// Counters.
    pub fn stats(&self) -> RadioStats {
        self.state.borrow().stats
    }
    /// Every USB operation so far (control requests as literals for tests).
    pub fn usb_log(&self) -> Vec<UsbOp> {
        self.state.borrow().log.clone()
    }
    /// Current channel of the dongle.
    pub fn channel(&self) -> u8 {
        self.state.borrow().dongle.channel
    }
    /// Inline mode of the dongle (0, 1, 2).
    pub fn inline_mode(&self) -> u8 {
        self.state.borrow().dongle.inline
    }

    /// Spend one transfer time (batched by `min_sleep`).
    async fn transfer_delay(&self) {
        let d = {
            let mut s = self.state.borrow_mut();
            let t = s.faults.transfer_time;
            s.sleep_debt += t;
            if s.sleep_debt < s.faults.min_sleep {
                return;
            }
            std::mem::take(&mut s.sleep_debt)
        };
        self.clock.sleep(d).await;
    }

    fn check_disconnect(&self) -> Result<(), TransportError> {
        let mut s = self.state.borrow_mut();
        let requested = s.crazyflies.iter().any(|cf| std::mem::take(&mut cf.borrow_mut().disconnect_requested));
        if requested {
            s.connected = false;
        }
        if s.connected {
            Ok(())
        } else {
            Err(TransportError::Disconnected)
        }
    }

    fn kind(&self) -> RadioKind {
        let info = self.device_info();
        RadioKind::from_descriptors(Some(&info.product), info.bcd_device)
    }

    /// A vendor request as the dongle decodes it (the codec's device side: what it STALLs
    /// is `Err`). On the 2.0, channel, address, rate and ack requests turn inline mode off
    /// (crazyradio2-firmware src/legacy_usb.c, the control handler).
    fn control(&self, r: u8, v: u16, data: &[u8]) -> Result<(), TransportError> {
        let kind = self.kind();
        let now = self.clock.now();
        let mut s = self.state.borrow_mut();
        s.stats.control_requests += 1;
        if r == RadioRequest::LaunchBootloader as u8 {
            // The dongle reboots into its bootloader: gone from the bus.
            s.connected = false;
            return Ok(());
        }
        let cr2 = s.personality == RadioPersonality::Radio2;
        let ctl = ControlOut { request: r, value: v, index: 0, data: data.to_vec() };
        let cmd = RadioCommand::decode(&ctl, kind).map_err(|_| TransportError::Stall)?;
        let d = &mut s.dongle;
        match cmd {
            RadioCommand::SetChannel(c) => d.channel = c.get(),
            RadioCommand::SetAddress(a) => d.address = a.0,
            RadioCommand::SetDataRate(rate) => {
                // The control path maps 1 -> 1M and 2 -> 2M; 0 (250K) keeps the radio's rate
                // on the 2.0 but is remembered, so packets are then not sent.
                d.datarate = rate as u8;
                if !cr2 || rate != DataRate::Rate250K {
                    d.air_rate = rate as u8;
                }
            }
            RadioCommand::SetPower(p) => d.power = p,
            RadioCommand::SetArd(a) => d.ard = a,
            RadioCommand::SetArc(a) => d.arc = a,
            RadioCommand::SetAckEnable(on) => d.ack = on,
            RadioCommand::SetContCarrier(on) => d.carrier = on,
            RadioCommand::SetInlineMode(m) => d.inline = m as u8,
            RadioCommand::SetRadioMode(m) => {
                // Leaving sniffer mode, the firmware's USB thread still writes one packet from
                // its sniffer queue in the same pass, about 1 ms later (crazyradio2-firmware
                // src/legacy_usb.c usb_thread(), its k_msgq_get(&sniffer_queue, .., K_MSEC(1))).
                let last = (d.sniffer && m == RadioMode::Normal).then(|| sniffed_null_packet(now));
                d.sniffer = m == RadioMode::Sniffer;
                if let Some(p) = last {
                    s.in_queue.push_back((now + Duration::from_millis(1), p));
                }
            }
            RadioCommand::SetPacketLossSimulation { packet_loss_percent, ack_loss_percent } => {
                s.faults.uplink_loss = f64::from(packet_loss_percent) / 100.0;
                s.faults.ack_loss = f64::from(ack_loss_percent) / 100.0;
            }
            _ => {}
        }
        let turns_inline_off = matches!(
            cmd,
            RadioCommand::SetChannel(_)
                | RadioCommand::SetAddress(_)
                | RadioCommand::SetDataRate(_)
                | RadioCommand::SetAckEnable(_)
        );
        if cr2 && turns_inline_off {
            s.dongle.inline = 0;
        }
        Ok(())
    }

    /// One radio transaction for an OUT transfer; queues the IN answer.
    fn transaction(&self, out: &[u8]) {
        let now = self.clock.now();
        let mut s = self.state.borrow_mut();
        s.stats.transactions += 1;
        let cr2 = s.personality == RadioPersonality::Radio2;
        let inline = s.dongle.inline;
        let payload: Vec<u8> = if inline != 0 {
            // A malformed inline OUT is dropped by the firmware.
            let Ok((settings, payload)) = InlineSettings::decode_out(out) else { return };
            s.dongle.datarate = settings.datarate as u8;
            // crazyradio2-firmware src/legacy_usb.c (radio thread, inline branch) passes the
            // header's rate byte straight to esb_set_bitrate(), whose enum (src/esb.h
            // esbBitrate_t) is 1M = 0, 2M = 1; src/esb.c esb_set_bitrate() ignores any
            // other value. So inline 0 transmits at 1M, 1 at 2M, 2 leaves the rate alone.
            // Every release with inline mode (5.1-5.4) does this.
            match settings.datarate {
                DataRate::Rate250K => s.dongle.air_rate = 1,
                DataRate::Rate1M => s.dongle.air_rate = 2,
                DataRate::Rate2M => {}
            }
            s.dongle.ack = settings.ack_enable;
            s.dongle.channel = settings.channel.get();
            s.dongle.address = settings.address.0;
            payload.to_vec()
        } else {
            out.iter().take(32).copied().collect()
        };
        let d = s.dongle.clone();
        let invalid = cr2 && (d.channel > 100 || d.datarate == 0);
        let rate = DataRate::try_from(u16::from(d.air_rate)).ok();
        let target = s
            .crazyflies
            .iter()
            .find(|cf| {
                let o = &cf.borrow().opts;
                o.channel == d.channel && Some(o.datarate) == rate && o.address == d.address
            })
            .cloned();
        let mut ack: Option<Vec<u8>> = None;
        if let (false, Some(cf), false, false) = (invalid, target, d.carrier, d.sniffer) {
            if s.rng.random::<f64>() < s.faults.uplink_loss {
                s.stats.uplink_lost += 1;
            } else {
                let a = cf.borrow_mut().radio_packet(now, &payload);
                if d.ack && s.rng.random::<f64>() < s.faults.ack_loss {
                    s.stats.acks_lost += 1;
                } else {
                    ack = Some(a);
                }
            }
        }
        let retry = if ack.is_some() { s.rng.random_range(0..=d.arc.get().min(2)) } else { 0 };
        let answer = ProtoAck {
            status: AckStatus {
                received: ack.is_some(),
                power_detector: ack.is_some(),
                invalid_settings: invalid && inline != 0,
                retry,
            },
            rssi_dbm: ack.as_ref().map(|_| -45),
            payload: ack.unwrap_or_default(),
        };
        // Legacy mode without acks answers nothing (PA firmware/src/main.c, 2.0 legacy_usb.c).
        let answer = match inline {
            0 if !d.ack => None,
            0 => answer.encode_legacy().ok(),
            1 => answer.encode_inline(InlineMode::On).ok(),
            _ => answer.encode_inline(InlineMode::OnWithRssi).ok(),
        };
        let delay = s.faults.late_answers.iter().find(|(n, _)| *n == s.stats.transactions).map(|(_, d)| *d);
        if let Some(a) = answer.filter(|_| !s.faults.silent) {
            s.in_queue.push_back((now + delay.unwrap_or_default(), a));
            if let Some(w) = s.in_waker.take() {
                w.wake();
            }
        }
    }
}

impl UsbTransport for SimCrazyradio {
    fn device_info(&self) -> DeviceInfo {
        match self.state.borrow().personality {
            RadioPersonality::Pa => DeviceInfo {
                vendor_id: CRAZYRADIO_VID,
                product_id: CRAZYRADIO_PID,
                bcd_device: PA_BCD_DEVICE,
                product: "Crazyradio PA USB Dongle".into(),
                manufacturer: "Bitcraze".into(),
                serial: "E7E7E7E701".into(),
            },
            RadioPersonality::Radio2 => DeviceInfo {
                vendor_id: CRAZYRADIO_VID,
                product_id: CRAZYRADIO_PID,
                bcd_device: RADIO2_BCD_DEVICE,
                product: "Crazyradio 2.0".into(),
                manufacturer: "Bitcraze AB".into(),
                serial: "CR2SIM0001".into(),
            },
        }
    }

    fn control_out<'a>(
        &'a self,
        r: u8,
        v: u16,
        i: u16,
        data: &'a [u8],
    ) -> LocalBoxFuture<'a, Result<(), TransportError>> {
        async move {
            self.state.borrow_mut().log.push(UsbOp::ControlOut(r, v, i, data.to_vec()));
            self.check_disconnect()?;
            self.control(r, v, data)
        }
        .boxed_local()
    }

    fn control_in<'a>(&'a self, r: u8, v: u16, i: u16, l: u16) -> LocalBoxFuture<'a, Result<Vec<u8>, TransportError>> {
        async move {
            self.state.borrow_mut().log.push(UsbOp::ControlIn(r, v, i, l));
            self.check_disconnect()?;
            match r {
                // The dongle's own channel scan: not simulated, "nothing found".
                r if r == RadioRequest::ScanChannels as u8 => Ok(Vec::new()),
                _ => Err(TransportError::Stall),
            }
        }
        .boxed_local()
    }

    fn bulk_out<'a>(&'a self, e: u8, data: &'a [u8]) -> LocalBoxFuture<'a, Result<(), TransportError>> {
        async move {
            self.state.borrow_mut().log.push(UsbOp::BulkOut(e, data.to_vec()));
            self.transfer_delay().await;
            self.check_disconnect()?;
            self.transaction(data);
            self.check_disconnect()
        }
        .boxed_local()
    }

    fn bulk_in<'a>(&'a self, e: u8, l: usize) -> LocalBoxFuture<'a, Result<Vec<u8>, TransportError>> {
        async move {
            let generation = {
                let mut s = self.state.borrow_mut();
                s.log.push(UsbOp::BulkIn(e, l));
                s.abort_gen
            };
            let data = loop {
                // Ok(data) when an answer is readable, Err(t) when the next one is readable at t.
                let next = futures::future::poll_fn(|cx| {
                    let mut s = self.state.borrow_mut();
                    if !s.connected {
                        return Poll::Ready(Err(TransportError::Disconnected));
                    }
                    if s.abort_gen != generation {
                        return Poll::Ready(Err(TransportError::Aborted));
                    }
                    if s.dongle.sniffer {
                        return Poll::Ready(Ok(Ok(sniffed_packet(self.clock.now()))));
                    }
                    match s.in_queue.front() {
                        Some((t, _)) if *t > self.clock.now() => Poll::Ready(Ok(Err(*t))),
                        Some(_) => Poll::Ready(Ok(s.in_queue.pop_front().map(|(_, d)| d).ok_or(Duration::ZERO))),
                        None => {
                            s.in_waker = Some(cx.waker().clone());
                            Poll::Pending
                        }
                    }
                })
                .await?;
                match next {
                    Ok(d) => break d,
                    Err(t) => self.clock.sleep(t.saturating_sub(self.clock.now())).await,
                }
            };
            self.transfer_delay().await;
            let mut data = data;
            data.truncate(l);
            Ok(data)
        }
        .boxed_local()
    }

    fn abort_pending(&self) -> LocalBoxFuture<'_, Result<(), TransportError>> {
        async move {
            let mut s = self.state.borrow_mut();
            s.log.push(UsbOp::Abort);
            s.abort_gen += 1;
            if let Some(w) = s.in_waker.take() {
                w.wake();
            }
            if s.connected {
                Ok(())
            } else {
                Err(TransportError::Disconnected)
            }
        }
        .boxed_local()
    }
}

/// A sniffed null packet, 8 bytes: as short as an inline ack, and framed like one.
fn sniffed_null_packet(now: Duration) -> Vec<u8> {
    let packet =
        SnifferPacket { rssi: 60, pipe: 0, timestamp_us: now.as_micros() as u32, payload: NULL_PACKET.to_vec() };
    packet.encode().expect("a null packet fits a sniffer packet")
}

/// What a dongle left in sniffer mode keeps sending: another Crazyflie's traffic it hears,
/// here a full console packet, as the Crazyradio 2.0 frames it (`SnifferPacket`): 38 bytes,
/// longer than any inline ack, which is how the link recognises a stale sniffer packet.
fn sniffed_packet(now: Duration) -> Vec<u8> {
    let console = CrtpPacket::new(Port::CONSOLE, Channel::C0, vec![b'.'; MAX_PAYLOAD]).expect("a full console packet");
    let packet = SnifferPacket { rssi: 60, pipe: 0, timestamp_us: now.as_micros() as u32, payload: console.to_bytes() };
    packet.encode().expect("a CRTP packet fits a sniffer packet")
}
