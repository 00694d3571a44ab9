//! Log blocks: [`Crazyflie::log_stream`] for any TOC variables, the Lighthouse status
//! stream on it, and the log reset. Wire format: `lhgeo_crazyflie_protocol::log`.

use std::time::Duration;

use futures::stream::LocalBoxStream;
use futures::StreamExt;
use lhgeo_crazyflie_protocol::crtp::Port;
use lhgeo_crazyflie_protocol::lighthouse::STATUS_LOG_VARS;
use lhgeo_crazyflie_protocol::log::{
    LighthouseStatus, LogBlock, LogControl, LogControlReply, LogData, LogItemType, LogValue, LogVar, DATA_CHANNEL,
};
use lhgeo_crazyflie_protocol::Errno;

use super::toc::NoTocCache;
use super::Crazyflie;
use crate::connection::Connection;
use crate::error::ClientError;

/// One data packet of a log block, with its arrival time: the variables' values as
/// [`Crazyflie::log_stream`] gives them, or decoded into the codec's view of the block (e.g.
/// `LighthouseStatus` from [`Crazyflie::bs_status_stream`]).
#[derive(Clone, Debug, PartialEq)]
pub struct LogRecord<T = Vec<f64>> {
    /// Clock time of arrival.
    pub time: Duration,
    /// Firmware timestamp, ms (24 bits, wraps after about 4.7 h).
    pub timestamp_ms: u32,
    /// The variables' values, in the order asked for.
    pub values: T,
}

/// Deletes its log block when the stream that owns it is dropped, so finished streams do not
/// use up the firmware's 16 blocks (crazyflie-firmware log.c `LOG_MAX_BLOCKS`).
struct LogBlockGuard {
    conn: Connection,
    block: u8,
}

impl Drop for LogBlockGuard {
    fn drop(&mut self) {
        if let Ok(p) = (LogControl::DeleteBlock { block: self.block }).to_packet() {
            // Best effort: if the link is gone, so is the need.
            let _ = self.conn.send(p);
        }
    }
}

impl Crazyflie {
    /// One log-control request (5:1) and its `[cmd, block, result]` reply.
    async fn log_control(&self, c: &LogControl) -> Result<LogControlReply, ClientError> {
        let prefix = if matches!(c, LogControl::Reset) { 1 } else { 2 };
        let r = self.req(c.to_packet()?, prefix).await?;
        LogControlReply::decode(r.data()).map_err(|error| ClientError::Malformed { what: "log control reply", error })
    }

    /// Log `vars` (`group.name`, from the log TOC) every `period`: creates a log block, starts
    /// it and yields one [`LogRecord`] per data packet. The block is deleted when the stream is
    /// dropped. The start request is the one the firmware knows: START_BLOCK_V2 (ms) from
    /// protocol 8, else START_BLOCK (10 ms units, 10 ms..2.55 s); an ENOEXEC answer to V2 is
    /// retried as V1 (crazyflie-firmware log.c logControlProcess() answers unknown commands so).
    pub async fn log_stream(
        &self,
        vars: &[&str],
        period: Duration,
    ) -> Result<LocalBoxStream<'static, LogRecord>, ClientError> {
        let values = self.log_values(vars, period).await?;
        Ok(values
            .map(|(time, timestamp_ms, values)| LogRecord {
                time,
                timestamp_ms,
                values: values.iter().map(|v| v.as_f64()).collect(),
            })
            .boxed_local())
    }

    /// [`Crazyflie::log_stream`] with the values as the codec decoded them.
    async fn log_values(
        &self,
        vars: &[&str],
        period: Duration,
    ) -> Result<LocalBoxStream<'static, (Duration, u32, Vec<LogValue>)>, ClientError> {
        let toc = self.log_toc(&NoTocCache, &mut |_| {}).await?;
        let mut block_vars = Vec::with_capacity(vars.len());
        for &name in vars {
            let it = toc.get(name).ok_or_else(|| ClientError::NotFound(name.to_string()))?;
            block_vars.push(LogVar { id: it.id, ty: LogItemType::from_byte(it.type_byte)?.value_type });
        }
        let id = self.next_block.get().wrapping_add(1).max(1);
        self.next_block.set(id);
        let block = LogBlock::new(id, block_vars)?;
        // A block with this id may be left from an earlier session (ENOENT if not: fine).
        self.log_control(&LogControl::DeleteBlock { block: id }).await?;
        for c in block.create_requests() {
            match self.log_control(&c).await?.result {
                // EEXIST: our own earlier attempt (its reply was lost on an unsafe link).
                r if r == 0 || r == Errno::Eexist.code() => {}
                e => return Err(ClientError::LogBlock(e)),
            }
        }
        let rx = self.subscribe(Port::LOG, DATA_CHANNEL, Some(id));
        let start = LogControl::start(id, period, self.protocol().await?);
        let mut r = self.log_control(&start).await?;
        if r.result == Errno::Enoexec.code() && matches!(start, LogControl::StartBlock { .. }) {
            r = self.log_control(&LogControl::start_v1(id, period)).await?;
        }
        if r.result != 0 {
            return Err(ClientError::LogBlock(r.result));
        }
        let clock = self.clock.clone();
        let guard = LogBlockGuard { conn: self.conn.clone(), block: id };
        Ok(rx
            .filter_map(move |p| {
                let _keep = &guard;
                let rec = LogData::decode(p.data())
                    .ok()
                    .and_then(|d| Some((clock.now(), d.timestamp_ms, block.decode_values(&d).ok()?)));
                futures::future::ready(rec)
            })
            .boxed_local())
    }

    /// The Lighthouse status bitmaps (radio spec §6.6) every `period`, on the same log block
    /// machinery as [`Crazyflie::log_stream`]: the codec's `STATUS_LOG_VARS`, decoded by its
    /// `LighthouseStatus`.
    pub async fn bs_status_stream(
        &self,
        period: Duration,
    ) -> Result<LocalBoxStream<'static, LogRecord<LighthouseStatus>>, ClientError> {
        let names: Vec<String> = STATUS_LOG_VARS.iter().map(|(g, n, _)| format!("{g}.{n}")).collect();
        let names: Vec<&str> = names.iter().map(String::as_str).collect();
        let values = self.log_values(&names, period).await?;
        Ok(values
            .filter_map(|(time, timestamp_ms, v)| {
                let s = LighthouseStatus::from_values(&v).ok().map(|values| LogRecord { time, timestamp_ms, values });
                futures::future::ready(s)
            })
            .boxed_local())
    }

    /// Delete all log blocks (once after connecting: blocks of an earlier session run on until
    /// the firmware notices the link loss).
    pub async fn log_reset(&self) -> Result<(), ClientError> {
        self.log_control(&LogControl::Reset).await.map(|_| ())
    }
}
