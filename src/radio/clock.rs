//! The browser [`Clock`]: `performance.now()` and `setTimeout` (gloo-timers).

use std::time::Duration;

use futures::future::LocalBoxFuture;
use futures::FutureExt;
use lhgeo_crazyflie_link::Clock;

/// Monotonic page time and `setTimeout` timers (millisecond resolution,
/// rounded up so a timeout never fires early).
pub struct BrowserClock {
    performance: Option<web_sys::Performance>,
}

impl BrowserClock {
    /// The page's clock.
    pub fn new() -> Self {
        BrowserClock { performance: web_sys::window().and_then(|w| w.performance()) }
    }

    /// As the link crate's shared handle.
    pub fn shared() -> lhgeo_crazyflie_link::SharedClock {
        std::rc::Rc::new(Self::new())
    }
}

impl Default for BrowserClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for BrowserClock {
    fn now(&self) -> Duration {
        let ms = self.performance.as_ref().map(|p| p.now()).unwrap_or_else(js_sys::Date::now);
        Duration::from_secs_f64(ms.max(0.0) / 1000.0)
    }

    fn sleep(&self, d: Duration) -> LocalBoxFuture<'static, ()> {
        let ms = d.as_micros().div_ceil(1000).min(u32::MAX as u128) as u32;
        // A zero timeout still yields to the event loop once.
        gloo_timers::future::TimeoutFuture::new(ms).boxed_local()
    }
}

/// The clock for the in-page simulator: page time, but sub-millisecond
/// sleeps (the simulated USB transfer times) do not become 4 ms `setTimeout`s
/// (the browser clamps nested timers). They resolve as microtasks, and every
/// 16th is a real `setTimeout(0)`, so a link polling at full rate still yields
/// to the event loop (the page stays responsive) at roughly real-hardware speed.
pub struct PacedClock {
    inner: BrowserClock,
    count: std::cell::Cell<u32>,
}

impl PacedClock {
    /// A paced clock on the page's time base.
    pub fn new() -> Self {
        PacedClock { inner: BrowserClock::new(), count: std::cell::Cell::new(0) }
    }
}

impl Default for PacedClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for PacedClock {
    fn now(&self) -> Duration {
        self.inner.now()
    }

    fn sleep(&self, d: Duration) -> LocalBoxFuture<'static, ()> {
        if d >= Duration::from_millis(1) {
            return self.inner.sleep(d);
        }
        let n = self.count.get().wrapping_add(1);
        self.count.set(n);
        if n % 16 == 0 {
            return gloo_timers::future::TimeoutFuture::new(0).boxed_local();
        }
        let p = js_sys::Promise::resolve(&wasm_bindgen::JsValue::UNDEFINED);
        async move {
            let _ = wasm_bindgen_futures::JsFuture::from(p).await;
        }
        .boxed_local()
    }
}
