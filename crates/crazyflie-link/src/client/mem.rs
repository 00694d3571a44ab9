//! The memory subsystem: enumeration, and reads/writes in 24-byte chunks, each answered
//! before the next (as cflib). Ids come only from the enumeration: an id at or above the
//! count halts the firmware (crazyflie-firmware mem.c), and `MemCount::id` cannot make one.
//! Wire format: `lhgeo_crazyflie_protocol::mem`.

use lhgeo_crazyflie_protocol::crtp::CrtpPacket;
use lhgeo_crazyflie_protocol::mem::{read_chunks, write_chunks, MemCount, MemId, MemReply, MemRequest};

use super::{Crazyflie, Progress};
use crate::error::ClientError;

/// A memory of the Crazyflie.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MemoryInfo {
    /// Id for read/write.
    pub id: u8,
    /// Type code.
    pub mem_type: u8,
    /// Size in bytes.
    pub size: u32,
}

fn decode(p: &CrtpPacket, what: &'static str) -> Result<MemReply, ClientError> {
    MemReply::decode(p).map_err(|error| ClientError::Malformed { what, error })
}

impl Crazyflie {
    /// Enumerate memories (once per connection).
    pub async fn memories(&self) -> Result<Vec<MemoryInfo>, ClientError> {
        if let Some(m) = self.memories.borrow().clone() {
            return Ok(m);
        }
        let MemReply::Count(count) = decode(&self.req(MemRequest::GetCount.to_packet(), 1).await?, "mem count")? else {
            return Err(ClientError::UnexpectedReply("mem count"));
        };
        let mut v = Vec::new();
        for id in count.ids() {
            let MemReply::Info(info) = decode(&self.req(MemRequest::GetInfo(id).to_packet(), 2).await?, "mem info")?
            else {
                return Err(ClientError::UnexpectedReply("mem info"));
            };
            v.push(MemoryInfo { id: id.get(), mem_type: info.type_code, size: info.size });
        }
        *self.memories.borrow_mut() = Some(v.clone());
        Ok(v)
    }

    async fn mem_id(&self, id: u8) -> Result<MemId, ClientError> {
        let count = MemCount::new(self.memories().await?.len() as u8);
        count.id(id).map_err(|_| ClientError::NotFound(format!("memory {id}")))
    }

    /// Read `len` bytes at `addr` in 24-byte chunks, in address order.
    pub async fn mem_read(
        &self,
        id: u8,
        addr: u32,
        len: usize,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<Vec<u8>, ClientError> {
        let mem = self.mem_id(id).await?;
        let mut out = Vec::with_capacity(len);
        for req in read_chunks(mem, addr, len as u32)? {
            let MemRequest::Read { len: n, .. } = req else { continue };
            let MemReply::Read(r) = decode(&self.req(req.to_packet(), 5).await?, "mem read")? else {
                return Err(ClientError::UnexpectedReply("mem read"));
            };
            if r.status != 0 {
                return Err(ClientError::Device { op: "mem read", errno: r.status });
            }
            let d = r.data.get(..usize::from(n.get())).ok_or(ClientError::UnexpectedReply("short mem read"))?;
            out.extend_from_slice(d);
            progress(Progress { done: out.len(), total: len, cached: false });
        }
        Ok(out)
    }

    /// Write `data` at `addr` in 24-byte chunks, in address order, each acknowledged.
    pub async fn mem_write(
        &self,
        id: u8,
        addr: u32,
        data: &[u8],
        progress: &mut dyn FnMut(Progress),
    ) -> Result<(), ClientError> {
        let mem = self.mem_id(id).await?;
        let mut done = 0;
        for req in write_chunks(mem, addr, data)? {
            let MemRequest::Write { data: chunk, .. } = &req else { continue };
            let n = chunk.as_bytes().len();
            let MemReply::Write(w) = decode(&self.req(req.to_packet(), 5).await?, "mem write")? else {
                return Err(ClientError::UnexpectedReply("mem write"));
            };
            if w.status != 0 {
                return Err(ClientError::Device { op: "mem write", errno: w.status });
            }
            done += n;
            progress(Progress { done, total: data.len(), cached: false });
        }
        Ok(())
    }
}
