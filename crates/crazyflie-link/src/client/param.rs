//! Params by name through the TOC: read, write (echo-checked), SET_BY_NAME without a TOC,
//! and the values the firmware changes itself (VALUE_UPDATED). Wire format:
//! `lhgeo_crazyflie_protocol::param`.

use std::collections::BTreeMap;

use futures::stream::LocalBoxStream;
use futures::StreamExt;
use lhgeo_crazyflie_protocol::crtp::Port;
use lhgeo_crazyflie_protocol::param::{
    self as codec, ParamItemType, ParamTocItem, ReadReply, SetByName, SetByNameReply, ValueUpdated, WriteOutcome,
};
use lhgeo_crazyflie_protocol::Errno;

use super::toc::{NoTocCache, TocItem};
use super::Crazyflie;
use crate::error::ClientError;
use crate::proto::{Value, ValueType};

/// A param the firmware changed by itself.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamUpdate {
    /// `group.name`.
    pub name: String,
    /// New value.
    pub value: Value,
}

impl Crazyflie {
    pub(super) async fn param_item(&self, name: &str) -> Result<TocItem, ClientError> {
        let toc = self.param_toc(&NoTocCache, &mut |_| {}).await?;
        toc.get(name).cloned().ok_or_else(|| ClientError::NotFound(name.to_string()))
    }

    /// Read a param by `group.name`.
    pub async fn param_get(&self, name: &str) -> Result<Value, ClientError> {
        let it = self.param_item(name).await?;
        let r = self.req(codec::read_request(it.id), 2).await?;
        let reply =
            ReadReply::decode(r.data()).map_err(|error| ClientError::Malformed { what: "param read", error })?;
        if reply.status != 0 {
            return Err(ClientError::Device { op: "param read", errno: reply.status });
        }
        reply.value(it.value_type).map_err(|error| ClientError::Malformed { what: "param read", error })
    }

    /// Write a param by `group.name` (value converted to the param's type), checking the echo.
    /// A read-only param is refused here: the firmware would never answer.
    pub async fn param_set(&self, name: &str, value: Value) -> Result<(), ClientError> {
        let it = self.param_item(name).await?;
        if it.read_only() {
            return Err(ClientError::ReadOnly(name.to_string()));
        }
        let (group, short) = name.split_once('.').unwrap_or(("", name));
        let item = ParamTocItem {
            id: it.id,
            item_type: ParamItemType::from_byte(it.type_byte)?,
            group: group.to_string(),
            name: short.to_string(),
        };
        let write = codec::ParamWrite::new(&item, value.cast(it.value_type))?;
        let r = self.req(write.to_packet(), 2).await?;
        match write.decode_reply(r.data()) {
            Ok(WriteOutcome::Written) => Ok(()),
            Ok(WriteOutcome::NotFound) => Err(ClientError::Device { op: "param write", errno: Errno::Enoent.code() }),
            Err(error) => Err(ClientError::Malformed { what: "param write echo", error }),
        }
    }

    /// SET_BY_NAME (needs no TOC): `value`'s own type is sent.
    pub async fn param_set_by_name(&self, group: &str, name: &str, value: Value) -> Result<(), ClientError> {
        let req = SetByName::new(group, name, value)?;
        let p = req.to_packet();
        // The reply repeats `[0x00, group\0, name\0]`.
        let prefix_len = 1 + group.len() + 1 + name.len() + 1;
        let r = self.req(p, prefix_len).await?;
        let reply =
            SetByNameReply::decode(r.data()).map_err(|error| ClientError::Malformed { what: "set by name", error })?;
        match Errno::from_code(reply.result) {
            _ if reply.result == 0 => Ok(()),
            Some(Errno::Enoent) => Err(ClientError::NotFound(format!("{group}.{name}"))),
            Some(Errno::Eacces) => Err(ClientError::ReadOnly(format!("{group}.{name}"))),
            _ => Err(ClientError::Device { op: "param set by name", errno: reply.result }),
        }
    }

    /// Params the firmware changed by itself (VALUE_UPDATED), resolved through the param TOC.
    pub async fn param_updates(&self) -> Result<LocalBoxStream<'static, ParamUpdate>, ClientError> {
        let toc = self.param_toc(&NoTocCache, &mut |_| {}).await?;
        let by_id: BTreeMap<u16, (String, ValueType)> =
            toc.items.iter().map(|(n, it)| (it.id, (n.clone(), it.value_type))).collect();
        Ok(self
            .subscribe(Port::PARAM, codec::MISC_CHANNEL, Some(codec::MISC_VALUE_UPDATED))
            .filter_map(move |p| {
                let u = ValueUpdated::decode(p.data()).ok().and_then(|u| {
                    let (name, t) = by_id.get(&u.id)?;
                    Some(ParamUpdate { name: name.clone(), value: u.value(*t).ok()? })
                });
                futures::future::ready(u)
            })
            .boxed_local())
    }
}
