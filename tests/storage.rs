//! The IndexedDB session store in headless Chromium. Each test uses its own
//! database so that tests cannot see each other's records.
#![cfg(target_arch = "wasm32")]

use std::future::IntoFuture;

use idb::{Factory, TransactionMode};
use js_sys::{Function, Object, Reflect};
use lhgeo_app::storage::layout::{DATA_STORE, DB_VERSION, JSON_FIELD, META_STORE, SCHEMA_FIELD};
use lhgeo_app::storage::{
    error_from_js, new_session_id, SavedMeta, SessionMeta, SessionStore, StorageError, StoreOp, SCHEMA_VERSION,
};
use serde::{Deserialize, Serialize};
use wasm_bindgen::JsValue;
use wasm_bindgen_test::*;

wasm_bindgen_test_configure!(run_in_browser);

/// Stand-in for the session document: nested values, floats, options.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Doc {
    title: String,
    samples: Vec<[f64; 3]>,
    note: Option<String>,
}

fn doc(title: &str, n: usize) -> Doc {
    Doc {
        title: title.to_string(),
        samples: (0..n).map(|i| [i as f64 * 0.1, -1.5, 1e-9 * i as f64]).collect(),
        note: (n % 2 == 0).then(|| "even".to_string()),
    }
}

fn meta(id: &str, name: &str, updated_ms: f64, samples: u32) -> SessionMeta {
    SessionMeta { id: id.to_string(), name: name.to_string(), updated_ms, samples }
}

fn db_name(test: &str) -> String {
    format!("lhgeo-test-{test}-{}", new_session_id())
}

async fn open(name: &str) -> SessionStore {
    SessionStore::open_named(name).await.expect("open the test database")
}

fn ids(list: &[SavedMeta]) -> Vec<&str> {
    list.iter().map(|m| m.id.as_str()).collect()
}

/// A record the way some other program (or a broken disk) might leave it.
fn envelope(schema: f64, json: &str) -> JsValue {
    let obj = Object::new();
    Reflect::set(&obj, &SCHEMA_FIELD.into(), &schema.into()).unwrap();
    Reflect::set(&obj, &JSON_FIELD.into(), &json.into()).unwrap();
    obj.into()
}

/// Writes `value` under `key` straight into an object store, past the
/// session store's own checks.
async fn raw_put(db: &str, store: &str, key: &str, value: JsValue) {
    let db = Factory::new().unwrap().open(db, None).unwrap().await.unwrap();
    let tx = db.transaction(&[store], TransactionMode::ReadWrite).unwrap();
    let object_store = tx.object_store(store).unwrap();
    let put = object_store.put(&value, Some(&JsValue::from_str(key))).unwrap().into_future();
    let done = tx.into_future();
    put.await.unwrap();
    assert!(done.await.unwrap().is_committed());
    db.close();
}

#[wasm_bindgen_test]
async fn save_list_load_delete_round_trip() {
    let name = db_name("round-trip");
    let store = open(&name).await;
    assert_eq!(store.list().await.unwrap(), vec![]);

    let a = doc("a", 3);
    let b = doc("b", 4);
    let saved_a = store.save(&meta("a", "Lab A", 1_000.0, 3), &a).await.unwrap();
    let saved_b = store.save(&meta("b", "Hall", 2_000.0, 4), &b).await.unwrap();
    assert_eq!(saved_a.bytes, serde_json::to_string(&a).unwrap().len() as u64);
    assert_eq!(saved_b.problem, None);

    let list = store.list().await.unwrap();
    assert_eq!(ids(&list), ["b", "a"], "newest first");
    assert_eq!(list[0], saved_b);
    assert_eq!(list[1].name, "Lab A");
    assert_eq!(list[1].samples, 3);
    assert_eq!(list[1].meta(), meta("a", "Lab A", 1_000.0, 3));

    assert_eq!(store.load::<Doc>("a").await.unwrap(), a);
    assert_eq!(store.load::<Doc>("b").await.unwrap(), b);

    // Saving again replaces, it does not add.
    let a2 = doc("a, edited", 5);
    store.save(&meta("a", "Lab A", 3_000.0, 5), &a2).await.unwrap();
    let list = store.list().await.unwrap();
    assert_eq!(ids(&list), ["a", "b"]);
    assert_eq!(list[0].samples, 5);
    assert_eq!(store.load::<Doc>("a").await.unwrap(), a2);

    // A reopened connection (a reload) sees the same data.
    drop(store);
    let store = open(&name).await;
    assert_eq!(store.load::<Doc>("a").await.unwrap(), a2);

    store.delete("b").await.unwrap();
    assert_eq!(ids(&store.list().await.unwrap()), ["a"]);
    assert_eq!(store.load::<Doc>("b").await.unwrap_err(), StorageError::NotFound { id: "b".into() });
    // Deleting what is not there is not an error.
    store.delete("b").await.unwrap();
    assert_eq!(store.database_name(), name);
}

#[wasm_bindgen_test]
async fn last_session_pointer_survives_a_reload_and_follows_deletes() {
    let name = db_name("last");
    let store = open(&name).await;
    assert_eq!(store.last_session().await.unwrap(), None);

    store.save(&meta("one", "One", 1.0, 0), &doc("1", 0)).await.unwrap();
    store.save(&meta("two", "Two", 2.0, 0), &doc("2", 0)).await.unwrap();
    store.set_last_session(Some("one")).await.unwrap();
    drop(store);

    let store = open(&name).await;
    assert_eq!(store.last_session().await.unwrap().as_deref(), Some("one"));
    store.set_last_session(Some("two")).await.unwrap();
    assert_eq!(store.last_session().await.unwrap().as_deref(), Some("two"));

    // Deleting another session leaves the pointer alone ...
    store.delete("one").await.unwrap();
    assert_eq!(store.last_session().await.unwrap().as_deref(), Some("two"));
    // ... deleting the pointed-to one clears it.
    store.delete("two").await.unwrap();
    assert_eq!(store.last_session().await.unwrap(), None);

    // A pointer to a session that is not saved restores nothing.
    store.set_last_session(Some("ghost")).await.unwrap();
    assert_eq!(store.last_session().await.unwrap(), None);

    store.save(&meta("three", "Three", 3.0, 0), &doc("3", 0)).await.unwrap();
    store.set_last_session(Some("three")).await.unwrap();
    store.set_last_session(None).await.unwrap();
    assert_eq!(store.last_session().await.unwrap(), None);
}

#[wasm_bindgen_test]
async fn a_corrupt_record_is_reported_for_its_id_and_hides_nothing() {
    let name = db_name("corrupt");
    let store = open(&name).await;
    let good1 = doc("good 1", 2);
    let good2 = doc("good 2", 3);
    store.save(&meta("good1", "Good 1", 10.0, 2), &good1).await.unwrap();
    store.save(&meta("good2", "Good 2", 20.0, 3), &good2).await.unwrap();
    store.save(&meta("bad-data", "Bad data", 30.0, 1), &doc("x", 1)).await.unwrap();
    store.save(&meta("wrong-shape", "Wrong", 40.0, 1), &doc("y", 1)).await.unwrap();

    // Session text that is not JSON, a record that is not an envelope, an
    // envelope without text, and JSON of some other type.
    raw_put(&name, DATA_STORE, "bad-data", envelope(1.0, "{\"title\": \"trunc")).await;
    raw_put(&name, DATA_STORE, "not-envelope", JsValue::from_f64(42.0)).await;
    raw_put(&name, META_STORE, "not-envelope", JsValue::from_str("garbage")).await;
    raw_put(&name, DATA_STORE, "wrong-shape", envelope(1.0, "{\"title\": 7}")).await;
    raw_put(&name, META_STORE, "bad-meta", envelope(1.0, "not json at all")).await;
    raw_put(&name, META_STORE, "no-schema", Object::new().into()).await;

    for id in ["bad-data", "not-envelope", "wrong-shape"] {
        match store.load::<Doc>(id).await {
            Err(StorageError::Corrupt { id: got, detail }) => {
                assert_eq!(got, id);
                assert!(!detail.is_empty());
            }
            other => panic!("{id}: expected Corrupt, got {other:?}"),
        }
    }
    let msg = store.load::<Doc>("bad-data").await.unwrap_err().to_string();
    assert!(msg.contains("bad-data") && msg.contains("other saved sessions"), "{msg}");

    // The others still load ...
    assert_eq!(store.load::<Doc>("good1").await.unwrap(), good1);
    assert_eq!(store.load::<Doc>("good2").await.unwrap(), good2);

    // ... and the list shows everything, damaged entries with their id.
    let list = store.list().await.unwrap();
    let mut listed = ids(&list);
    listed.sort();
    assert_eq!(listed, ["bad-data", "bad-meta", "good1", "good2", "no-schema", "not-envelope", "wrong-shape"]);
    for entry in &list {
        let damaged_meta = ["bad-meta", "no-schema", "not-envelope"].contains(&entry.id.as_str());
        match &entry.problem {
            Some(StorageError::Corrupt { id, .. }) => {
                assert!(damaged_meta, "{} listed as corrupt", entry.id);
                assert_eq!(id, &entry.id);
                assert_eq!(entry.label(), entry.id);
            }
            None => assert!(!damaged_meta, "{} not flagged", entry.id),
            other => panic!("{}: unexpected {other:?}", entry.id),
        }
    }
    let good = list.iter().find(|m| m.id == "good2").unwrap();
    assert_eq!((good.name.as_str(), good.samples), ("Good 2", 3));

    // A damaged session can be deleted like any other.
    store.delete("bad-meta").await.unwrap();
    store.delete("not-envelope").await.unwrap();
    assert!(!ids(&store.list().await.unwrap()).contains(&"bad-meta"));
}

#[wasm_bindgen_test]
async fn a_newer_format_is_refused_not_misread() {
    let name = db_name("schema");
    let store = open(&name).await;
    store.save(&meta("old", "Old", 1.0, 1), &doc("old", 1)).await.unwrap();
    let future = SCHEMA_VERSION + 1;
    // Valid JSON of the right shape: only the version says it must not be read.
    let text = serde_json::to_string(&doc("from the future", 1)).unwrap();
    raw_put(&name, DATA_STORE, "future", envelope(f64::from(future), &text)).await;
    raw_put(
        &name,
        META_STORE,
        "future",
        envelope(f64::from(future), r#"{"id":"future","name":"F","updated_ms":5,"samples":1,"bytes":1}"#),
    )
    .await;

    let expected = StorageError::SchemaTooNew { id: Some("future".into()), found: future, supported: SCHEMA_VERSION };
    assert_eq!(store.load::<Doc>("future").await.unwrap_err(), expected);
    let list = store.list().await.unwrap();
    let entry = list.iter().find(|m| m.id == "future").expect("listed");
    assert_eq!(entry.problem.as_ref(), Some(&expected));
    assert!(list.iter().any(|m| m.id == "old" && m.problem.is_none()));
    assert!(expected.to_string().contains("newer version of lhgeo"));

    // A database whose layout is newer than this code is refused as a whole.
    let newer = db_name("schema-db");
    let db = Factory::new().unwrap().open(&newer, Some(DB_VERSION + 1)).unwrap().await.unwrap();
    db.close();
    assert_eq!(
        SessionStore::open_named(&newer).await.unwrap_err(),
        StorageError::SchemaTooNew { id: None, found: DB_VERSION + 1, supported: DB_VERSION }
    );
}

#[wasm_bindgen_test]
fn quota_exceeded_dom_exception_maps_to_quota_exceeded() {
    let quota: JsValue =
        web_sys::DomException::new_with_message_and_name("The quota has been exceeded.", "QuotaExceededError")
            .unwrap()
            .into();
    let err = error_from_js(&quota, StoreOp::Save("Lab A"));
    assert_eq!(err, StorageError::QuotaExceeded { session: "Lab A".into() });
    let msg = err.to_string();
    assert!(msg.contains("Lab A") && msg.contains("still open in this page"), "{msg}");
    assert!(msg.contains("export it") && msg.contains("delete old saved sessions"), "{msg}");

    // Newer Chromium makes QuotaExceededError its own DOMException subclass;
    // the name is what counts, so any object carrying it maps the same way.
    let plain = Object::new();
    Reflect::set(&plain, &"name".into(), &"QuotaExceededError".into()).unwrap();
    assert!(matches!(error_from_js(&plain.into(), StoreOp::Save("x")), StorageError::QuotaExceeded { .. }));

    // Opening, not saving: nothing to keep in memory, the store is just unusable.
    assert!(matches!(error_from_js(&quota, StoreOp::Open), StorageError::Unavailable { .. }));

    let other: JsValue = web_sys::DomException::new_with_message_and_name("bad key", "DataError").unwrap().into();
    match error_from_js(&other, StoreOp::Delete("s1")) {
        StorageError::Other { action, detail } => {
            assert!(action.contains("s1"), "{action}");
            assert_eq!(detail, "DataError: bad key");
        }
        e => panic!("{e:?}"),
    }
}

/// Makes this database's writes fail as a full disk does, until the returned
/// function is called. `throw`: `put` throws at once. `abort`: the requests
/// succeed and the transaction then aborts with `QuotaExceededError` as its
/// error, which is how Chromium reports a full disk at commit.
fn simulate_full_disk(db: &str, mode: &str) -> Function {
    let install = Function::new_with_args(
        "dbName, mode",
        r#"
        const storeProto = IDBObjectStore.prototype;
        const txProto = IDBTransaction.prototype;
        const origPut = storeProto.put;
        const origError = Object.getOwnPropertyDescriptor(txProto, 'error');
        const mine = (tx) => tx.db.name === dbName;
        const quota = () => new DOMException('The quota has been exceeded.', 'QuotaExceededError');
        storeProto.put = function (...args) {
          if (!mine(this.transaction)) return origPut.apply(this, args);
          if (mode === 'throw') throw quota();
          const request = origPut.apply(this, args);
          const tx = this.transaction;
          if (this.name === 'meta') {
            request.addEventListener('success', () => { tx.lhgeoFull = true; tx.abort(); });
          }
          return request;
        };
        Object.defineProperty(txProto, 'error', {
          configurable: true,
          get() { return this.lhgeoFull ? quota() : origError.get.call(this); },
        });
        return () => {
          storeProto.put = origPut;
          Object.defineProperty(txProto, 'error', origError);
        };
        "#,
    );
    install.call2(&JsValue::NULL, &db.into(), &mode.into()).unwrap().into()
}

#[wasm_bindgen_test]
async fn a_full_disk_reports_quota_and_keeps_the_saved_version() {
    for mode in ["throw", "abort"] {
        let name = db_name(&format!("quota-{mode}"));
        let store = open(&name).await;
        let v1 = doc("v1", 2);
        store.save(&meta("s", "Lab A", 1.0, 2), &v1).await.unwrap();

        let restore = simulate_full_disk(&name, mode);
        let result = store.save(&meta("s", "Lab A", 2.0, 3), &doc("v2", 3)).await;
        restore.call0(&JsValue::NULL).unwrap();

        assert_eq!(result.unwrap_err(), StorageError::QuotaExceeded { session: "Lab A".into() }, "mode {mode}");
        // Nothing half-written: the previous save is intact, metadata included.
        assert_eq!(store.load::<Doc>("s").await.unwrap(), v1, "mode {mode}");
        let list = store.list().await.unwrap();
        assert_eq!((list.len(), list[0].samples), (1, 2), "mode {mode}");
        // Once there is room again, saving works.
        store.save(&meta("s", "Lab A", 3.0, 3), &doc("v3", 3)).await.unwrap();
        assert_eq!(store.load::<Doc>("s").await.unwrap().title, "v3");
    }
}

#[wasm_bindgen_test]
fn session_ids_are_distinct() {
    let a = new_session_id();
    let b = new_session_id();
    assert_ne!(a, b);
    assert!(a.starts_with('s'));
}

/// The size the page must handle: 16 stations × 2000 samples with raw
/// angles. Logs the timings (shown with `--nocapture`) and keeps a loose
/// bound so a pathological slowdown fails.
#[wasm_bindgen_test]
async fn a_large_session_round_trips() {
    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Big {
        samples: Vec<Vec<(u8, [f32; 4], f64)>>,
    }
    let big = Big {
        samples: (0..2000)
            .map(|i| {
                (0..16u8)
                    .map(|s| {
                        let x = i as f32 * 1e-3 + f32::from(s);
                        (s, [x, -x, x * 0.5, x.sin()], 1.7e12 + i as f64 * 20.0)
                    })
                    .collect()
            })
            .collect(),
    };
    let store = open(&db_name("large")).await;
    let now = || js_sys::Date::now();
    let t0 = now();
    let saved = store.save(&meta("big", "Big", 1.0, 2000), &big).await.unwrap();
    let t1 = now();
    let back: Big = store.load("big").await.unwrap();
    let t2 = now();
    assert_eq!(back, big);
    // The part that runs on the calling thread, for comparison.
    let text = serde_json::to_string(&big).unwrap();
    let t3 = now();
    let _: Big = serde_json::from_str(&text).unwrap();
    let t4 = now();
    console_log!(
        "large session: {} bytes of JSON, save {:.0} ms (serde_json alone {:.0} ms), load {:.0} ms (alone {:.0} ms)",
        saved.bytes,
        t1 - t0,
        t3 - t2,
        t2 - t1,
        t4 - t3
    );
    assert!(t1 - t0 < 10_000.0 && t2 - t1 < 10_000.0);
}

#[wasm_bindgen_test]
async fn the_browser_reports_storage_use() {
    let store = open(&db_name("use")).await;
    store.save(&meta("s", "S", 1.0, 0), &doc("s", 10)).await.unwrap();
    let used = lhgeo_app::storage::storage_use().await.expect("Chromium has navigator.storage.estimate");
    assert!(used.quota_bytes > 0.0 && used.used_bytes >= 0.0, "{used:?}");
    // Whether persistence is granted is the browser's choice; asking must not fail.
    let _ = lhgeo_app::storage::request_persistent_storage().await;
}
