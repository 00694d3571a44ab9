//! The page's persistent session store.
//!
//! * [`SessionStore`] (wasm32 only): calibration sessions kept in the
//!   browser's IndexedDB as serde values, with a list for the "saved
//!   sessions" view and a pointer to the last open session so a reload comes
//!   back to it.
//! * [`StorageError`]: everything that can go wrong, with a `Display` meant
//!   for the user (what failed, which session, what to do).
//! * [`autosave`]: a pure policy deciding *when* to save (debounce, never
//!   dropping the last change, retry after a failure). Host-tested.
//!
//! The error and metadata types are portable so that reducers can hold them
//! and be tested natively; only the IndexedDB code needs a browser.

pub mod autosave;

#[cfg(target_arch = "wasm32")]
mod idb_store;

#[cfg(target_arch = "wasm32")]
pub use idb_store::{
    error_from_js, layout, new_session_id, request_persistent_storage, storage_use, SessionStore, StorageUse, StoreOp,
};

use serde::{Deserialize, Serialize};

/// Version of what this module writes into a record (the envelope and the
/// payload together). Bump it when the stored session type changes in a way
/// older code would misread: records with a higher number are refused with
/// [`StorageError::SchemaTooNew`] instead of being parsed.
pub const SCHEMA_VERSION: u32 = 1;

/// What the caller knows about a session when saving it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SessionMeta {
    /// Stable key of the session (see `new_session_id`).
    pub id: String,
    /// Name shown in the list of saved sessions.
    pub name: String,
    /// Last change, milliseconds since the Unix epoch (`Date.now()`).
    pub updated_ms: f64,
    /// Number of samples, shown in the list.
    pub samples: u32,
}

/// One entry of `SessionStore::list`: the
/// metadata saved with the session plus what the store measured.
#[derive(Clone, Debug, PartialEq)]
pub struct SavedMeta {
    pub id: String,
    pub name: String,
    pub updated_ms: f64,
    pub samples: u32,
    /// Size of the stored session, in bytes of JSON text.
    pub bytes: u64,
    /// `Some` when this entry cannot be opened: its metadata is damaged
    /// ([`StorageError::Corrupt`], `name` is then empty) or was written by a
    /// newer lhgeo ([`StorageError::SchemaTooNew`]). Such an entry is still
    /// listed so that the user sees it and can delete it.
    pub problem: Option<StorageError>,
}

impl SavedMeta {
    /// The metadata as the caller saved it.
    pub fn meta(&self) -> SessionMeta {
        SessionMeta { id: self.id.clone(), name: self.name.clone(), updated_ms: self.updated_ms, samples: self.samples }
    }

    /// The name to show: the saved name, or the id when there is none.
    pub fn label(&self) -> &str {
        if self.name.is_empty() {
            &self.id
        } else {
            &self.name
        }
    }
}

/// What can go wrong with saved sessions. Every message says what failed,
/// for which session, and what the user can do.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum StorageError {
    /// No usable IndexedDB: private browsing, storage blocked for this site,
    /// a sandboxed page, or the database was closed under us.
    #[error("Saved sessions are not available: {reason}. The session stays open in this page until you close it; export it to keep a copy.")]
    Unavailable { reason: String },
    /// The browser's storage quota is used up.
    #[error("Browser storage is full: session \u{201c}{session}\u{201d} could not be saved. It is still open in this page: export it, or delete old saved sessions to free space.")]
    QuotaExceeded { session: String },
    /// A record that cannot be read back. Only that session is affected.
    #[error("Saved session \u{201c}{id}\u{201d} is damaged and cannot be opened ({detail}). The other saved sessions are not affected; you can delete this one.")]
    Corrupt { id: String, detail: String },
    /// Written by a newer lhgeo: refused rather than misread.
    #[error("{} was saved by a newer version of lhgeo (storage format {found}, this page reads up to {supported}). Reload the page to get the newer version; nothing was changed.", schema_subject(.id))]
    SchemaTooNew { id: Option<String>, found: u32, supported: u32 },
    /// No session with this id (deleted, possibly in another tab).
    #[error("Saved session \u{201c}{id}\u{201d} no longer exists (it may have been deleted in another tab).")]
    NotFound { id: String },
    /// Anything else the browser reported.
    #[error("Could not {action}: {detail}.")]
    Other { action: String, detail: String },
}

fn schema_subject(id: &Option<String>) -> String {
    match id {
        Some(id) => format!("Saved session \u{201c}{id}\u{201d}"),
        None => "The saved-sessions database".to_string(),
    }
}

impl StorageError {
    /// The session this error is about, if any.
    pub fn session_id(&self) -> Option<&str> {
        match self {
            StorageError::Corrupt { id, .. } | StorageError::NotFound { id } => Some(id),
            StorageError::SchemaTooNew { id, .. } => id.as_deref(),
            _ => None,
        }
    }

    /// Whether retrying later can help; a damaged record or a newer format
    /// stays what it is, a full disk or a blocked database may change.
    pub fn is_transient(&self) -> bool {
        matches!(
            self,
            StorageError::QuotaExceeded { .. } | StorageError::Unavailable { .. } | StorageError::Other { .. }
        )
    }
}

/// What a browser error name means for the store. Split out of the
/// JavaScript mapping so that the decision itself is host-tested.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ErrorClass {
    Quota,
    /// The database on disk has a higher version than this code opens.
    VersionTooNew,
    /// The database cannot be used at all (closed, blocked, refused).
    Unavailable,
    Other,
}

/// Classifies a `DOMException` (or `Error`) name.
pub fn classify_error_name(name: &str) -> ErrorClass {
    match name {
        // Firefox used its internal name for the same condition in older versions.
        "QuotaExceededError" | "NS_ERROR_DOM_QUOTA_REACHED" => ErrorClass::Quota,
        "VersionError" => ErrorClass::VersionTooNew,
        // InvalidStateError: the connection was closed (another tab upgraded
        // the database) or, in old Firefox private windows, IndexedDB refused.
        // SecurityError: opaque origin, sandboxed iframe, storage blocked.
        // UnknownError: Chrome's answer when the profile's database is broken.
        "InvalidStateError" | "SecurityError" | "NotAllowedError" | "UnknownError" => ErrorClass::Unavailable,
        _ => ErrorClass::Other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quota_names_are_quota() {
        assert_eq!(classify_error_name("QuotaExceededError"), ErrorClass::Quota);
        assert_eq!(classify_error_name("NS_ERROR_DOM_QUOTA_REACHED"), ErrorClass::Quota);
        assert_eq!(classify_error_name("VersionError"), ErrorClass::VersionTooNew);
        assert_eq!(classify_error_name("SecurityError"), ErrorClass::Unavailable);
        assert_eq!(classify_error_name("DataError"), ErrorClass::Other);
    }

    #[test]
    fn messages_say_what_where_and_what_to_do() {
        let quota = StorageError::QuotaExceeded { session: "Lab A".into() }.to_string();
        assert!(quota.contains("Lab A") && quota.contains("still open") && quota.contains("export"));
        assert!(quota.contains("delete old saved sessions"));

        let corrupt = StorageError::Corrupt { id: "s-1".into(), detail: "not JSON".into() }.to_string();
        assert!(corrupt.contains("s-1") && corrupt.contains("not JSON") && corrupt.contains("other saved sessions"));

        let newer = StorageError::SchemaTooNew { id: Some("s-2".into()), found: 7, supported: 1 }.to_string();
        assert!(newer.contains("s-2") && newer.contains("format 7") && newer.contains("up to 1"));
        let newer_db = StorageError::SchemaTooNew { id: None, found: 3, supported: 1 }.to_string();
        assert!(newer_db.starts_with("The saved-sessions database"));

        let unavailable = StorageError::Unavailable { reason: "private browsing".into() }.to_string();
        assert!(unavailable.contains("private browsing") && unavailable.contains("export"));
    }

    #[test]
    fn only_changeable_conditions_are_transient() {
        assert!(StorageError::QuotaExceeded { session: "x".into() }.is_transient());
        assert!(!StorageError::Corrupt { id: "x".into(), detail: String::new() }.is_transient());
        assert!(!StorageError::SchemaTooNew { id: None, found: 2, supported: 1 }.is_transient());
    }

    #[test]
    fn label_falls_back_to_the_id() {
        let mut m =
            SavedMeta { id: "s-9".into(), name: String::new(), updated_ms: 0.0, samples: 0, bytes: 0, problem: None };
        assert_eq!(m.label(), "s-9");
        m.name = "Hall".into();
        assert_eq!(m.label(), "Hall");
    }
}
