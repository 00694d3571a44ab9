//! [`SessionStore`]: sessions in IndexedDB, through the `idb` crate.
//!
//! Layout (see [`layout`]): one database with three object stores, all with
//! out-of-line string keys (the session id):
//!
//! * `meta`: small records for the list (name, time, sample count, size),
//!   so listing never reads the sessions themselves;
//! * `data`: the sessions;
//! * `pointers`: the id of the last open session, under one fixed key.
//!
//! Every `meta` and `data` value is an object `{ schema, json }`: the format
//! version ([`SCHEMA_VERSION`]) next to the serde_json text. The version is
//! read before the text, so a record written by a newer lhgeo is refused
//! rather than misread, and a record that is not of this shape at all is
//! reported as damaged for its id only. JSON text (not a structured-clone
//! object) keeps the stored bytes exactly what serde wrote, and its length
//! is the size shown to the user.

use std::future::IntoFuture;
use std::rc::Rc;

use idb::{Database, Factory, ObjectStoreParams, TransactionMode, TransactionResult};
use js_sys::{Object, Reflect};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use wasm_bindgen::{JsCast, JsValue};

use super::{classify_error_name, ErrorClass, SavedMeta, SessionMeta, StorageError, SCHEMA_VERSION};

/// The persisted layout: part of the stored format, hence public.
pub mod layout {
    /// Database used by [`SessionStore::open`](super::SessionStore::open).
    pub const DB_NAME: &str = "lhgeo-sessions";
    /// IndexedDB version: the set of object stores. A database found with
    /// a higher version was made by a newer lhgeo.
    pub const DB_VERSION: u32 = 1;
    pub const META_STORE: &str = "meta";
    pub const DATA_STORE: &str = "data";
    pub const POINTER_STORE: &str = "pointers";
    /// Key in [`POINTER_STORE`] whose value is the last open session's id.
    pub const LAST_SESSION_KEY: &str = "last-session";
    /// Field of a record holding its format version.
    pub const SCHEMA_FIELD: &str = "schema";
    /// Field of a record holding its serde_json text.
    pub const JSON_FIELD: &str = "json";
}

use layout::{DATA_STORE, DB_VERSION, JSON_FIELD, LAST_SESSION_KEY, META_STORE, POINTER_STORE, SCHEMA_FIELD};

/// What the store was doing when an error happened; it words the message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StoreOp<'a> {
    Open,
    List,
    Load(&'a str),
    /// Saving the session with this name (or id, when it has no name).
    Save(&'a str),
    Delete(&'a str),
    LastSession,
}

impl StoreOp<'_> {
    fn action(&self) -> String {
        match self {
            StoreOp::Open => "open the saved-sessions database".to_string(),
            StoreOp::List => "list the saved sessions".to_string(),
            StoreOp::Load(id) => format!("open saved session \u{201c}{id}\u{201d}"),
            StoreOp::Save(name) => format!("save session \u{201c}{name}\u{201d}"),
            StoreOp::Delete(id) => format!("delete saved session \u{201c}{id}\u{201d}"),
            StoreOp::LastSession => "remember the last open session".to_string(),
        }
    }
}

/// Maps an error value the browser raised (a `DOMException`, or any object
/// with a `name`) during `op` to a [`StorageError`].
pub fn error_from_js(value: &JsValue, op: StoreOp<'_>) -> StorageError {
    let name = field_string(value, "name").unwrap_or_default();
    let message = field_string(value, "message").unwrap_or_default();
    let detail = match (name.is_empty(), message.is_empty()) {
        (false, false) => format!("{name}: {message}"),
        (false, true) => name.clone(),
        (true, false) => message.clone(),
        (true, true) => js_text(value),
    };
    match (classify_error_name(&name), op) {
        (ErrorClass::Quota, StoreOp::Save(session)) => StorageError::QuotaExceeded { session: session.to_string() },
        (ErrorClass::Quota, StoreOp::Open) => {
            StorageError::Unavailable { reason: "the browser's storage for this site is full".to_string() }
        }
        (ErrorClass::Unavailable, StoreOp::Open) => {
            StorageError::Unavailable { reason: format!("the browser refused to open the database ({detail})") }
        }
        (ErrorClass::Unavailable, _) if name == "InvalidStateError" => StorageError::Unavailable {
            reason: "the database was closed, probably because lhgeo was updated in another tab; reload this page"
                .to_string(),
        },
        (ErrorClass::Unavailable, _) => StorageError::Unavailable { reason: format!("the browser refused ({detail})") },
        _ => StorageError::Other { action: op.action(), detail },
    }
}

fn field_string(value: &JsValue, field: &str) -> Option<String> {
    if !value.is_object() {
        return None;
    }
    Reflect::get(value, &JsValue::from_str(field)).ok()?.as_string()
}

fn js_text(value: &JsValue) -> String {
    value.as_string().unwrap_or_else(|| format!("{value:?}"))
}

/// The JavaScript value behind an `idb` error, when it carries one.
fn idb_cause(err: &idb::Error) -> Option<JsValue> {
    use idb::Error as E;
    match err {
        E::DomException(e) => Some(e.clone().into()),
        E::AddFailed(v)
        | E::ClearFailed(v)
        | E::CountFailed(v)
        | E::DeleteFailed(v)
        | E::GetAllFailed(v)
        | E::GetAllKeysFailed(v)
        | E::GetFailed(v)
        | E::GetKeyFailed(v)
        | E::IndexedDbNotFound(v)
        | E::IndexedDbOpenFailed(v)
        | E::ObjectStoreCreateFailed(v)
        | E::ObjectStoreNotFound(v)
        | E::TransactionCommitError(v)
        | E::TransactionOpenFailed(v)
        | E::UpdateFailed(v) => Some(v.clone()),
        _ => None,
    }
}

fn from_idb(err: idb::Error, op: StoreOp<'_>) -> StorageError {
    match idb_cause(&err) {
        Some(value) => error_from_js(&value, op),
        None => StorageError::Other { action: op.action(), detail: err.to_string() },
    }
}

/// A fresh session id: time-ordered, with a random tail so two tabs
/// starting a session in the same millisecond do not collide.
pub fn new_session_id() -> String {
    let ms = js_sys::Date::now() as u64;
    let tail = (js_sys::Math::random() * f64::from(1u32 << 24)) as u32;
    format!("s{ms:x}-{tail:06x}")
}

/// How much of the browser's storage this site uses, as the browser tells.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StorageUse {
    pub used_bytes: f64,
    pub quota_bytes: f64,
    /// Whether the browser promised not to evict this site's data when the
    /// disk runs low (see [`request_persistent_storage`]).
    pub persistent: bool,
}

fn storage_manager() -> Option<web_sys::StorageManager> {
    Some(web_sys::window()?.navigator().storage())
}

/// Storage use of this site; `None` when the browser does not say.
pub async fn storage_use() -> Option<StorageUse> {
    let manager = storage_manager()?;
    let estimate: web_sys::StorageEstimate =
        wasm_bindgen_futures::JsFuture::from(manager.estimate().ok()?).await.ok()?.unchecked_into();
    let persistent = match manager.persisted() {
        Ok(p) => wasm_bindgen_futures::JsFuture::from(p).await.ok().and_then(|v| v.as_bool()).unwrap_or(false),
        Err(_) => false,
    };
    Some(StorageUse { used_bytes: estimate.get_usage()?, quota_bytes: estimate.get_quota()?, persistent })
}

/// Asks the browser to keep saved sessions even when the disk runs low
/// (without it, browsers may evict a site's IndexedDB under pressure).
/// Chromium decides silently from how much the site is used; Firefox asks
/// the user. Returns whether storage is now persistent.
pub async fn request_persistent_storage() -> bool {
    let Some(promise) = storage_manager().and_then(|m| m.persist().ok()) else {
        return false;
    };
    wasm_bindgen_futures::JsFuture::from(promise).await.ok().and_then(|v| v.as_bool()).unwrap_or(false)
}

/// The metadata record as stored.
#[derive(Serialize, Deserialize)]
struct MetaRecord {
    id: String,
    name: String,
    updated_ms: f64,
    samples: u32,
    bytes: u64,
}

fn record(json: &str) -> JsValue {
    let obj = Object::new();
    // Setting a data property on a fresh plain object cannot fail.
    let _ = Reflect::set(&obj, &JsValue::from_str(SCHEMA_FIELD), &JsValue::from(SCHEMA_VERSION));
    let _ = Reflect::set(&obj, &JsValue::from_str(JSON_FIELD), &JsValue::from_str(json));
    obj.into()
}

/// The JSON text of a stored record, after checking its format version.
fn record_text(id: &str, value: &JsValue) -> Result<String, StorageError> {
    let corrupt = |detail: &str| StorageError::Corrupt { id: id.to_string(), detail: detail.to_string() };
    if !value.is_object() {
        return Err(corrupt("the record is not one lhgeo wrote"));
    }
    let schema = Reflect::get(value, &JsValue::from_str(SCHEMA_FIELD))
        .ok()
        .and_then(|v| v.as_f64())
        .ok_or_else(|| corrupt("the record has no format version"))?;
    if !(schema >= 1.0 && schema.fract() == 0.0 && schema <= f64::from(u32::MAX)) {
        return Err(corrupt(&format!("the format version {schema} is not valid")));
    }
    let schema = schema as u32;
    if schema > SCHEMA_VERSION {
        return Err(StorageError::SchemaTooNew { id: Some(id.to_string()), found: schema, supported: SCHEMA_VERSION });
    }
    // Older formats would be migrated here; version 1 is the first.
    Reflect::get(value, &JsValue::from_str(JSON_FIELD))
        .ok()
        .and_then(|v| v.as_string())
        .ok_or_else(|| corrupt("the record has no session text"))
}

fn saved_meta(id: String, value: &JsValue) -> SavedMeta {
    let parsed = record_text(&id, value).and_then(|text| {
        serde_json::from_str::<MetaRecord>(&text).map_err(|e| StorageError::Corrupt {
            id: id.clone(),
            detail: format!("its list entry does not read back: {e}"),
        })
    });
    match parsed {
        Ok(m) => {
            SavedMeta { id, name: m.name, updated_ms: m.updated_ms, samples: m.samples, bytes: m.bytes, problem: None }
        }
        Err(problem) => {
            SavedMeta { id, name: String::new(), updated_ms: 0.0, samples: 0, bytes: 0, problem: Some(problem) }
        }
    }
}

/// Calibration sessions saved in this browser. Cheap to clone: clones share
/// one database connection, which is closed when the last clone is dropped.
#[derive(Clone, Debug)]
pub struct SessionStore {
    inner: Rc<Inner>,
}

#[derive(Debug)]
struct Inner {
    db: Database,
    name: String,
}

impl Drop for Inner {
    fn drop(&mut self) {
        self.db.close();
    }
}

impl SessionStore {
    /// Opens (creating on first use) the page's session database.
    pub async fn open() -> Result<SessionStore, StorageError> {
        Self::open_named(layout::DB_NAME).await
    }

    /// Opens the session database called `name` (tests use their own).
    pub async fn open_named(name: &str) -> Result<SessionStore, StorageError> {
        let factory = Factory::new().map_err(|_| StorageError::Unavailable {
            reason: "this browser gives the page no IndexedDB (private browsing, or site data blocked in the \
                     browser's settings)"
                .to_string(),
        })?;
        let mut request = factory.open(name, Some(DB_VERSION)).map_err(|e| from_idb(e, StoreOp::Open))?;
        request.on_upgrade_needed(|event| {
            use idb::DatabaseEvent;
            let Ok(db) = event.database() else { return };
            let existing = db.store_names();
            for store in [META_STORE, DATA_STORE, POINTER_STORE] {
                if !existing.iter().any(|s| s == store) {
                    // A failure here aborts the upgrade, and the open
                    // request reports it.
                    let _ = db.create_object_store(store, ObjectStoreParams::new());
                }
            }
        });
        let mut db = match request.await {
            Ok(db) => db,
            Err(err) => {
                let value = idb_cause(&err);
                let name_of = value.as_ref().and_then(|v| field_string(v, "name"));
                if name_of.as_deref().map(classify_error_name) == Some(ErrorClass::VersionTooNew) {
                    return Err(StorageError::SchemaTooNew {
                        id: None,
                        found: stored_version(&factory, name).await.unwrap_or(0),
                        supported: DB_VERSION,
                    });
                }
                return Err(from_idb(err, StoreOp::Open));
            }
        };
        // Let a newer lhgeo in another tab upgrade the database instead of
        // waiting for this tab forever; this tab's next access then reports
        // that the database was closed.
        db.on_version_change(|event| {
            if let Some(target) = event.target() {
                target.unchecked_into::<web_sys::IdbDatabase>().close();
            }
        });
        Ok(SessionStore { inner: Rc::new(Inner { db, name: name.to_string() }) })
    }

    /// Name of the underlying IndexedDB database.
    pub fn database_name(&self) -> &str {
        &self.inner.name
    }

    /// Every saved session, newest first. A damaged entry is listed with its
    /// id and `problem` set, and does not hide the others.
    pub async fn list(&self) -> Result<Vec<SavedMeta>, StorageError> {
        let op = StoreOp::List;
        let tx = self.inner.db.transaction(&[META_STORE], TransactionMode::ReadOnly).map_err(|e| from_idb(e, op))?;
        let store = tx.object_store(META_STORE).map_err(|e| from_idb(e, op))?;
        let keys = store.get_all_keys(None, None).map_err(|e| from_idb(e, op))?.into_future();
        let values = store.get_all(None, None).map_err(|e| from_idb(e, op))?.into_future();
        let keys = keys.await.map_err(|e| from_idb(e, op))?;
        let values = values.await.map_err(|e| from_idb(e, op))?;
        let mut list: Vec<SavedMeta> =
            keys.into_iter().zip(values).map(|(key, value)| saved_meta(js_text(&key), &value)).collect();
        lhgeo_geometry::ordered::sort_by(&mut list, |a, b| {
            b.updated_ms.total_cmp(&a.updated_ms).then_with(|| a.id.cmp(&b.id))
        });
        Ok(list)
    }

    /// The session saved under `id`.
    pub async fn load<T: DeserializeOwned>(&self, id: &str) -> Result<T, StorageError> {
        let op = StoreOp::Load(id);
        let tx = self.inner.db.transaction(&[DATA_STORE], TransactionMode::ReadOnly).map_err(|e| from_idb(e, op))?;
        let store = tx.object_store(DATA_STORE).map_err(|e| from_idb(e, op))?;
        let value = store
            .get(JsValue::from_str(id))
            .map_err(|e| from_idb(e, op))?
            .await
            .map_err(|e| from_idb(e, op))?
            .ok_or_else(|| StorageError::NotFound { id: id.to_string() })?;
        let text = record_text(id, &value)?;
        serde_json::from_str(&text).map_err(|e| StorageError::Corrupt {
            id: id.to_string(),
            detail: format!("the session does not read back: {e}"),
        })
    }

    /// Saves (or replaces) the session `meta.id` with `payload`, metadata
    /// and session in one transaction: either both are written or neither.
    pub async fn save<T: Serialize + ?Sized>(
        &self,
        meta: &SessionMeta,
        payload: &T,
    ) -> Result<SavedMeta, StorageError> {
        let label = if meta.name.is_empty() { &meta.id } else { &meta.name };
        let op = StoreOp::Save(label);
        let json = serde_json::to_string(payload).map_err(|e| StorageError::Other {
            action: op.action(),
            detail: format!("the session cannot be written as JSON: {e}"),
        })?;
        let saved = SavedMeta {
            id: meta.id.clone(),
            name: meta.name.clone(),
            updated_ms: meta.updated_ms,
            samples: meta.samples,
            bytes: json.len() as u64,
            problem: None,
        };
        let meta_json = serde_json::to_string(&MetaRecord {
            id: saved.id.clone(),
            name: saved.name.clone(),
            updated_ms: saved.updated_ms,
            samples: saved.samples,
            bytes: saved.bytes,
        })
        .map_err(|e| StorageError::Other { action: op.action(), detail: e.to_string() })?;

        let tx = self
            .inner
            .db
            .transaction(&[META_STORE, DATA_STORE], TransactionMode::ReadWrite)
            .map_err(|e| from_idb(e, op))?;
        let meta_store = tx.object_store(META_STORE).map_err(|e| from_idb(e, op))?;
        let data_store = tx.object_store(DATA_STORE).map_err(|e| from_idb(e, op))?;
        let key = JsValue::from_str(&meta.id);
        let cause = |e: idb::Error| write_error(&meta_store.transaction(), e, op);
        // Futures are made at once so that each request has its listeners
        // before the browser can answer it.
        let put_data = data_store.put(&record(&json), Some(&key)).map_err(cause)?.into_future();
        let put_meta = meta_store.put(&record(&meta_json), Some(&key)).map_err(cause)?.into_future();
        let done = tx.into_future();
        put_data.await.map_err(cause)?;
        put_meta.await.map_err(cause)?;
        finish(&meta_store.transaction(), done.await, op)?;
        Ok(saved)
    }

    /// Deletes the session `id` (no error if there is none). If it was the
    /// last open session, the pointer is cleared too.
    pub async fn delete(&self, id: &str) -> Result<(), StorageError> {
        let op = StoreOp::Delete(id);
        let tx = self
            .inner
            .db
            .transaction(&[META_STORE, DATA_STORE, POINTER_STORE], TransactionMode::ReadWrite)
            .map_err(|e| from_idb(e, op))?;
        let meta_store = tx.object_store(META_STORE).map_err(|e| from_idb(e, op))?;
        let data_store = tx.object_store(DATA_STORE).map_err(|e| from_idb(e, op))?;
        let pointers = tx.object_store(POINTER_STORE).map_err(|e| from_idb(e, op))?;
        let key = JsValue::from_str(id);
        let cause = |e: idb::Error| write_error(&meta_store.transaction(), e, op);
        let del_meta = meta_store.delete(key.clone()).map_err(cause)?.into_future();
        let del_data = data_store.delete(key).map_err(cause)?.into_future();
        let last = pointers.get(JsValue::from_str(LAST_SESSION_KEY)).map_err(cause)?.into_future();
        let done = tx.into_future();
        del_meta.await.map_err(cause)?;
        del_data.await.map_err(cause)?;
        // Still inside the transaction: its requests' answers keep it open.
        if last.await.map_err(cause)?.and_then(|v| v.as_string()).as_deref() == Some(id) {
            pointers.delete(JsValue::from_str(LAST_SESSION_KEY)).map_err(cause)?.await.map_err(cause)?;
        }
        finish(&meta_store.transaction(), done.await, op)
    }

    /// Remembers `id` as the session to reopen after a reload (`None`
    /// forgets it).
    pub async fn set_last_session(&self, id: Option<&str>) -> Result<(), StorageError> {
        let op = StoreOp::LastSession;
        let tx =
            self.inner.db.transaction(&[POINTER_STORE], TransactionMode::ReadWrite).map_err(|e| from_idb(e, op))?;
        let store = tx.object_store(POINTER_STORE).map_err(|e| from_idb(e, op))?;
        let cause = |e: idb::Error| write_error(&store.transaction(), e, op);
        let key = JsValue::from_str(LAST_SESSION_KEY);
        match id {
            Some(id) => {
                let put = store.put(&JsValue::from_str(id), Some(&key)).map_err(cause)?.into_future();
                let done = tx.into_future();
                put.await.map_err(cause)?;
                finish(&store.transaction(), done.await, op)
            }
            None => {
                let del = store.delete(key).map_err(cause)?.into_future();
                let done = tx.into_future();
                del.await.map_err(cause)?;
                finish(&store.transaction(), done.await, op)
            }
        }
    }

    /// The session to reopen after a reload: the last one set with
    /// [`set_last_session`](Self::set_last_session), if it is still saved.
    pub async fn last_session(&self) -> Result<Option<String>, StorageError> {
        let op = StoreOp::LastSession;
        let tx = self
            .inner
            .db
            .transaction(&[POINTER_STORE, META_STORE], TransactionMode::ReadOnly)
            .map_err(|e| from_idb(e, op))?;
        let pointers = tx.object_store(POINTER_STORE).map_err(|e| from_idb(e, op))?;
        let meta_store = tx.object_store(META_STORE).map_err(|e| from_idb(e, op))?;
        let Some(id) = pointers
            .get(JsValue::from_str(LAST_SESSION_KEY))
            .map_err(|e| from_idb(e, op))?
            .await
            .map_err(|e| from_idb(e, op))?
            .and_then(|v| v.as_string())
        else {
            return Ok(None);
        };
        let exists = meta_store
            .get_key(JsValue::from_str(&id))
            .map_err(|e| from_idb(e, op))?
            .await
            .map_err(|e| from_idb(e, op))?
            .is_some();
        Ok(exists.then_some(id))
    }
}

/// The version of the database on disk, read by opening it without asking
/// for one (only after our open failed with `VersionError`).
async fn stored_version(factory: &Factory, name: &str) -> Option<u32> {
    let db = factory.open(name, None).ok()?.await.ok()?;
    let version = db.version().ok();
    db.close();
    version
}

/// A failed request in a write transaction: when the transaction was
/// aborted, its error is the root cause (a request then only says
/// `AbortError`), so prefer it.
fn write_error(tx: &idb::Transaction, err: idb::Error, op: StoreOp<'_>) -> StorageError {
    match tx.error() {
        Some(cause) => error_from_js(&cause.into(), op),
        None => from_idb(err, op),
    }
}

/// Turns the end of a write transaction into a result. Chrome reports a full
/// disk only here: every request succeeded, then the commit aborts with
/// `QuotaExceededError` as the transaction's error.
fn finish(
    tx: &idb::Transaction,
    outcome: Result<TransactionResult, idb::Error>,
    op: StoreOp<'_>,
) -> Result<(), StorageError> {
    match outcome {
        Ok(TransactionResult::Committed) => Ok(()),
        Ok(TransactionResult::Aborted) => Err(match tx.error() {
            Some(cause) => error_from_js(&cause.into(), op),
            None => StorageError::Other { action: op.action(), detail: "the browser aborted the write".to_string() },
        }),
        Err(err) => Err(write_error(tx, err, op)),
    }
}
