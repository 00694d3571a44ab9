//! Injectable time: the link never reads the OS clock or spawns threads, so it
//! runs in wasm (the app implements [`Clock`] with `performance.now()` and
//! `setTimeout`) and deterministically in native tests ([`VirtualClock`]).

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::future::Future;
use std::pin::Pin;
use std::rc::Rc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::task::{Context, Poll, Waker};
use std::time::Duration;

use futures::future::LocalBoxFuture;
use futures::task::ArcWake;
use futures::FutureExt;

/// Monotonic time and timers. Single-threaded; the futures need not be `Send`.
pub trait Clock {
    /// Time since an arbitrary fixed origin (monotonic).
    fn now(&self) -> Duration;
    /// Complete after `d` (a zero duration still yields once).
    fn sleep(&self, d: Duration) -> LocalBoxFuture<'static, ()>;
}

/// Shared clock handle used throughout the crate.
pub type SharedClock = Rc<dyn Clock>;

/// Race `fut` against `clock.sleep(timeout)`: `None` if the timer won.
pub async fn timeout<F: Future>(clock: &dyn Clock, d: Duration, fut: F) -> Option<F::Output> {
    let sleep = clock.sleep(d);
    futures::pin_mut!(fut);
    match futures::future::select(fut, sleep).await {
        futures::future::Either::Left((v, _)) => Some(v),
        futures::future::Either::Right(((), _)) => None,
    }
}

/// Discrete-event virtual time for tests, the simulator and benchmarks.
///
/// Time only moves when every future driven by [`VirtualClock::run`] is
/// waiting for a timer: it then jumps to the earliest deadline. So a test of
/// ten simulated seconds runs in milliseconds, deterministically.
#[derive(Clone, Default)]
pub struct VirtualClock {
    inner: Rc<RefCell<ClockInner>>,
}

#[derive(Default)]
struct ClockInner {
    now: Duration,
    next_id: u64,
    timers: BTreeMap<(Duration, u64), Option<Waker>>,
}

impl VirtualClock {
    /// A clock at t = 0.
    pub fn new() -> Self {
        Self::default()
    }

    /// This clock as a [`SharedClock`].
    pub fn shared(&self) -> SharedClock {
        Rc::new(self.clone())
    }

    /// Move time forward by `d` without firing timers early (they fire on the next poll).
    pub fn advance(&self, d: Duration) {
        let wakers: Vec<Waker> = {
            let mut inner = self.inner.borrow_mut();
            inner.now += d;
            let now = inner.now;
            inner.timers.iter_mut().filter(|((t, _), _)| *t <= now).filter_map(|(_, w)| w.take()).collect()
        };
        wakers.into_iter().for_each(Waker::wake);
    }

    /// Jump to the earliest pending timer and wake it; `false` if there is none.
    fn fire_next(&self) -> bool {
        let waker = {
            let mut inner = self.inner.borrow_mut();
            let Some((&(deadline, id), _)) = inner.timers.iter().next() else {
                return false;
            };
            let w = inner.timers.remove(&(deadline, id)).flatten();
            if deadline > inner.now {
                inner.now = deadline;
            }
            w
        };
        if let Some(w) = waker {
            w.wake();
        }
        true
    }

    /// Drive `fut` to completion on the current thread (`futures::executor::block_on`),
    /// advancing virtual time whenever it is idle.
    ///
    /// # Panics
    /// If `fut` waits for something other than this clock's timers with no
    /// timer pending (a deadlock in virtual time).
    pub fn run<F: Future>(&self, fut: F) -> F::Output {
        futures::executor::block_on(Driven { clock: self.clone(), fut: Box::pin(fut) })
    }
}

impl Clock for VirtualClock {
    fn now(&self) -> Duration {
        self.inner.borrow().now
    }
    fn sleep(&self, d: Duration) -> LocalBoxFuture<'static, ()> {
        let key = {
            let mut inner = self.inner.borrow_mut();
            inner.next_id += 1;
            let key = (inner.now + d, inner.next_id);
            inner.timers.insert(key, None);
            key
        };
        VirtualSleep { clock: self.clone(), key, yielded: false }.boxed_local()
    }
}

struct VirtualSleep {
    clock: VirtualClock,
    key: (Duration, u64),
    yielded: bool,
}

impl Future for VirtualSleep {
    type Output = ();
    fn poll(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<()> {
        let key = self.key;
        let clock = self.clock.clone();
        let mut inner = clock.inner.borrow_mut();
        if inner.now >= key.0 {
            if !self.yielded && key.0 == inner.now && inner.timers.contains_key(&key) {
                // A zero-length sleep: yield once so loops cannot starve others.
                drop(inner);
                self.yielded = true;
                cx.waker().wake_by_ref();
                return Poll::Pending;
            }
            inner.timers.remove(&key);
            return Poll::Ready(());
        }
        self.yielded = true;
        inner.timers.insert(key, Some(cx.waker().clone()));
        Poll::Pending
    }
}

impl Drop for VirtualSleep {
    fn drop(&mut self) {
        if let Ok(mut inner) = self.clock.inner.try_borrow_mut() {
            inner.timers.remove(&self.key);
        }
    }
}

struct Driven<F> {
    clock: VirtualClock,
    fut: Pin<Box<F>>,
}

struct Flag {
    woken: AtomicBool,
    outer: Waker,
}

impl ArcWake for Flag {
    fn wake_by_ref(arc_self: &Arc<Self>) {
        arc_self.woken.store(true, Ordering::SeqCst);
        arc_self.outer.wake_by_ref();
    }
}

impl<F: Future> Future for Driven<F> {
    type Output = F::Output;
    fn poll(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<F::Output> {
        loop {
            let flag = Arc::new(Flag { woken: AtomicBool::new(false), outer: cx.waker().clone() });
            let waker = futures::task::waker(flag.clone());
            let mut inner_cx = Context::from_waker(&waker);
            if let Poll::Ready(v) = self.fut.as_mut().poll(&mut inner_cx) {
                return Poll::Ready(v);
            }
            if flag.woken.load(Ordering::SeqCst) {
                continue;
            }
            if !self.clock.fire_next() {
                panic!("virtual-time deadlock: future pending with no timer armed");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sleeps_advance_virtual_time_in_order() {
        let clock = VirtualClock::new();
        let c = clock.clone();
        let order = clock.run(async move {
            let log = RefCell::new(Vec::new());
            let a = async {
                c.sleep(Duration::from_millis(30)).await;
                log.borrow_mut().push(("a", c.now()));
            };
            let b = async {
                c.sleep(Duration::from_millis(10)).await;
                log.borrow_mut().push(("b", c.now()));
            };
            futures::join!(a, b);
            log.into_inner()
        });
        assert_eq!(order, vec![("b", Duration::from_millis(10)), ("a", Duration::from_millis(30))]);
    }

    #[test]
    fn timeout_cancels_and_does_not_move_time() {
        let clock = VirtualClock::new();
        let c = clock.clone();
        let r = clock.run(async move {
            let fast = timeout(&c, Duration::from_secs(5), c.sleep(Duration::from_millis(1))).await;
            let t = c.now();
            c.sleep(Duration::from_millis(1)).await;
            (fast, t, c.now())
        });
        assert_eq!(r, (Some(()), Duration::from_millis(1), Duration::from_millis(2)));
    }
}
