//! A small safe binding over Debian's liblcm C API (liblcm-dev 1.3.1).
//!
//! Why by hand: the API used is eight functions and one struct, so the
//! `extern` block below is shorter than a bindgen build step (which would
//! also need libclang on every build machine). The crates.io `lcm` crate
//! does not fit either: it only creates an instance from `LCM_DEFAULT_URL`
//! (no URL argument, so no `?ttl=0` and no per-test port) and allocates on
//! every publish (it encodes into a fresh `Vec` and builds a `CString` for
//! the channel each time).
//!
//! - [`Lcm::new`] creates an instance from a provider URL
//!   (`udpm://239.255.76.67:7667?ttl=0`, `memq://`, `file://...`).
//! - [`Lcm::publish`] sends caller-owned bytes on a pre-made [`Channel`]:
//!   this binding allocates nothing per message (liblcm itself sends the
//!   UDP datagram with `sendmsg`). [`Lcm::publish_message`] encodes a
//!   `protocol::lcm` message into a caller buffer first, also without
//!   allocation.
//! - [`Lcm::subscribe`] registers a Rust closure; a C trampoline calls it
//!   from [`Lcm::handle`] / [`Lcm::handle_timeout`] on the calling thread.
//!   A panic in a handler is caught at the C boundary and resumed after
//!   liblcm returns.
//! - [`Lcm::fileno`] gives the descriptor to `poll` on.
//! - [`Lcm::set_queue_capacity`]: liblcm queues only 30 messages per
//!   subscription by default and drops the rest.

use std::any::Any;
use std::ffi::{c_char, c_int, c_uint, c_void, CStr, CString};
use std::fmt;
use std::os::fd::{AsRawFd, RawFd};
use std::ptr::NonNull;
use std::time::Duration;

use protocol::lcm::{DecodeError, EncodeError, LcmMessage};

#[allow(non_camel_case_types)]
mod ffi {
    use super::*;

    #[repr(C)]
    pub struct lcm_t {
        _private: [u8; 0],
    }
    #[repr(C)]
    pub struct lcm_subscription_t {
        _private: [u8; 0],
    }
    /// `lcm_recv_buf_t` from lcm.h.
    #[repr(C)]
    pub struct lcm_recv_buf_t {
        pub data: *mut c_void,
        pub data_size: u32,
        pub recv_utime: i64,
        pub lcm: *mut lcm_t,
    }
    pub type lcm_msg_handler_t = unsafe extern "C" fn(
        rbuf: *const lcm_recv_buf_t,
        channel: *const c_char,
        user: *mut c_void,
    );

    extern "C" {
        pub fn lcm_create(provider: *const c_char) -> *mut lcm_t;
        pub fn lcm_destroy(lcm: *mut lcm_t);
        pub fn lcm_get_fileno(lcm: *mut lcm_t) -> c_int;
        pub fn lcm_subscribe(
            lcm: *mut lcm_t,
            channel: *const c_char,
            handler: lcm_msg_handler_t,
            userdata: *mut c_void,
        ) -> *mut lcm_subscription_t;
        pub fn lcm_unsubscribe(lcm: *mut lcm_t, sub: *mut lcm_subscription_t) -> c_int;
        pub fn lcm_publish(
            lcm: *mut lcm_t,
            channel: *const c_char,
            data: *const c_void,
            datalen: c_uint,
        ) -> c_int;
        pub fn lcm_subscription_set_queue_capacity(sub: *mut lcm_subscription_t, n: c_int)
            -> c_int;
        pub fn lcm_handle(lcm: *mut lcm_t) -> c_int;
        pub fn lcm_handle_timeout(lcm: *mut lcm_t, timeout_millis: c_int) -> c_int;
    }
}

/// What went wrong, with enough context to act on.
#[derive(Debug)]
pub enum Error {
    /// `lcm_create` returned NULL.
    Create {
        /// The provider URL given.
        url: String,
    },
    /// A URL or channel name contains a NUL byte.
    Nul {
        /// Which argument.
        what: &'static str,
    },
    /// `lcm_publish` failed (e.g. no multicast route, message too large).
    Publish {
        /// liblcm's return code.
        code: i32,
        /// Bytes offered.
        len: usize,
    },
    /// The message is larger than liblcm accepts (u32 length).
    TooLarge {
        /// Bytes offered.
        len: usize,
    },
    /// `lcm_subscribe` returned NULL.
    Subscribe {
        /// The channel (regular expression) given.
        channel: String,
    },
    /// The subscription does not belong to this instance (or was removed).
    UnknownSubscription,
    /// `lcm_handle` / `lcm_handle_timeout` returned an error.
    Handle {
        /// liblcm's return code.
        code: i32,
    },
    /// Encoding a message into the caller's buffer failed.
    Encode(EncodeError),
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Create { url } => write!(
                f,
                "lcm_create({url:?}) failed; for udpm:// the host needs a multicast route, \
                 e.g. `ip link set lo multicast on; ip route add 224.0.0.0/4 dev lo` \
                 (and ttl=0 to keep packets on this machine)"
            ),
            Error::Nul { what } => write!(f, "{what} contains a NUL byte"),
            Error::Publish { code, len } => write!(
                f,
                "lcm_publish of {len} bytes failed ({code}); is there a multicast route \
                 (`ip route add 224.0.0.0/4 dev lo`)?"
            ),
            Error::TooLarge { len } => write!(f, "message of {len} bytes is too large for LCM"),
            Error::Subscribe { channel } => write!(f, "lcm_subscribe({channel:?}) failed"),
            Error::UnknownSubscription => write!(f, "unknown or already removed subscription"),
            Error::Handle { code } => write!(f, "lcm_handle failed ({code})"),
            Error::Encode(e) => write!(f, "encoding the message failed: {e}"),
        }
    }
}

impl std::error::Error for Error {}

impl From<EncodeError> for Error {
    fn from(e: EncodeError) -> Self {
        Error::Encode(e)
    }
}

/// A channel name made once (a C string), so publishing allocates nothing.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Channel(CString);

impl Channel {
    /// `name` must not contain NUL.
    pub fn new(name: &str) -> Result<Self, Error> {
        CString::new(name)
            .map(Channel)
            .map_err(|_| Error::Nul { what: "channel" })
    }
    /// The name.
    pub fn as_str(&self) -> &str {
        // Built from a &str.
        self.0.to_str().unwrap_or("")
    }
}

/// One received message, valid during the handler call.
#[derive(Clone, Copy, Debug)]
pub struct ReceivedMessage<'a> {
    channel: &'a CStr,
    /// The message bytes (fingerprint first).
    pub data: &'a [u8],
    /// Receive time, microseconds since the Unix epoch (liblcm's clock).
    pub recv_utime: i64,
}

impl<'a> ReceivedMessage<'a> {
    /// Channel name (`"<non-UTF-8>"` if it is not UTF-8).
    pub fn channel(&self) -> &'a str {
        self.channel.to_str().unwrap_or("<non-UTF-8>")
    }
    /// Channel name as received.
    pub fn channel_cstr(&self) -> &'a CStr {
        self.channel
    }
}

/// A handle to remove a subscription with [`Lcm::unsubscribe`].
#[derive(Debug, PartialEq, Eq)]
pub struct Subscription {
    id: u64,
}

type Handler = dyn FnMut(&ReceivedMessage<'_>) + Send;

struct Slot {
    handler: Box<Handler>,
    panic: Option<Box<dyn Any + Send>>,
}

struct Sub {
    id: u64,
    raw: *mut ffi::lcm_subscription_t,
    // Boxed so that its address (the C userdata) is stable.
    slot: Box<Slot>,
}

/// One liblcm instance. `Send` (it may move to the thread that handles
/// it) but not `Sync`: handle and publish from one thread, or make one
/// instance per thread.
pub struct Lcm {
    raw: NonNull<ffi::lcm_t>,
    subs: Vec<Sub>,
    next_id: u64,
    url: String,
}

// SAFETY: liblcm has no thread affinity; &mut self / !Sync keep calls on
// one instance from racing, and handlers are Send.
unsafe impl Send for Lcm {}

unsafe extern "C" fn trampoline(
    rbuf: *const ffi::lcm_recv_buf_t,
    channel: *const c_char,
    user: *mut c_void,
) {
    // SAFETY: `user` is the Slot registered with this subscription, alive
    // until lcm_unsubscribe; liblcm passes a valid rbuf and channel for the
    // duration of the call; we are inside lcm_handle with &mut Lcm held.
    let slot = unsafe { &mut *(user as *mut Slot) };
    if slot.panic.is_some() {
        return;
    }
    let rbuf = unsafe { &*rbuf };
    let data: &[u8] = if rbuf.data.is_null() || rbuf.data_size == 0 {
        &[]
    } else {
        unsafe { std::slice::from_raw_parts(rbuf.data as *const u8, rbuf.data_size as usize) }
    };
    let msg = ReceivedMessage {
        channel: unsafe { CStr::from_ptr(channel) },
        data,
        recv_utime: rbuf.recv_utime,
    };
    let handler = &mut slot.handler;
    if let Err(p) = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| handler(&msg))) {
        slot.panic = Some(p);
    }
}

impl Lcm {
    /// Creates an instance from a provider URL, e.g.
    /// `udpm://239.255.76.67:7667?ttl=0` (this machine only) or `memq://`.
    pub fn new(url: &str) -> Result<Self, Error> {
        let c = CString::new(url).map_err(|_| Error::Nul { what: "URL" })?;
        // SAFETY: valid C string; NULL is handled.
        let raw = unsafe { ffi::lcm_create(c.as_ptr()) };
        let raw = NonNull::new(raw).ok_or_else(|| Error::Create {
            url: url.to_string(),
        })?;
        Ok(Lcm {
            raw,
            subs: Vec::new(),
            next_id: 0,
            url: url.to_string(),
        })
    }

    /// The URL this instance was created from.
    pub fn url(&self) -> &str {
        &self.url
    }

    /// Publishes `data` on `channel`. Allocates nothing in this binding.
    pub fn publish(&self, channel: &Channel, data: &[u8]) -> Result<(), Error> {
        let len = c_uint::try_from(data.len()).map_err(|_| Error::TooLarge { len: data.len() })?;
        // SAFETY: valid instance, C string and buffer for the call.
        let code = unsafe {
            ffi::lcm_publish(
                self.raw.as_ptr(),
                channel.0.as_ptr(),
                data.as_ptr() as *const c_void,
                len,
            )
        };
        if code != 0 {
            return Err(Error::Publish {
                code,
                len: data.len(),
            });
        }
        Ok(())
    }

    /// Encodes `msg` into `buf` and publishes it; returns the bytes sent.
    /// Allocates nothing (size `buf` with `M::MAX_ENCODED_LEN`).
    pub fn publish_message<M: LcmMessage>(
        &self,
        channel: &Channel,
        msg: &M,
        buf: &mut [u8],
    ) -> Result<usize, Error> {
        let n = msg.encode(buf)?;
        self.publish(channel, &buf[..n])?;
        Ok(n)
    }

    /// Calls `handler` for every message on channels matching `channel`
    /// (a POSIX regular expression, as in liblcm), from `handle*`.
    pub fn subscribe<F>(&mut self, channel: &str, handler: F) -> Result<Subscription, Error>
    where
        F: FnMut(&ReceivedMessage<'_>) + Send + 'static,
    {
        let c = CString::new(channel).map_err(|_| Error::Nul { what: "channel" })?;
        let mut slot = Box::new(Slot {
            handler: Box::new(handler),
            panic: None,
        });
        let user = &mut *slot as *mut Slot as *mut c_void;
        // SAFETY: valid instance and C string; `user` outlives the
        // subscription (kept in self.subs until unsubscribe or drop).
        let raw = unsafe { ffi::lcm_subscribe(self.raw.as_ptr(), c.as_ptr(), trampoline, user) };
        if raw.is_null() {
            return Err(Error::Subscribe {
                channel: channel.to_string(),
            });
        }
        let id = self.next_id;
        self.next_id += 1;
        self.subs.push(Sub { id, raw, slot });
        Ok(Subscription { id })
    }

    /// Subscribes with decoding: `handler` gets `M::decode` of each
    /// message (a typed error for wrong or damaged bytes) and the raw message.
    pub fn subscribe_message<M, F>(
        &mut self,
        channel: &str,
        mut handler: F,
    ) -> Result<Subscription, Error>
    where
        M: LcmMessage,
        F: FnMut(Result<M, DecodeError>, &ReceivedMessage<'_>) + Send + 'static,
    {
        self.subscribe(channel, move |m| handler(M::decode(m.data), m))
    }

    /// Removes a subscription.
    pub fn unsubscribe(&mut self, sub: Subscription) -> Result<(), Error> {
        let i = self
            .subs
            .iter()
            .position(|s| s.id == sub.id)
            .ok_or(Error::UnknownSubscription)?;
        let s = self.subs.remove(i);
        // SAFETY: `s.raw` came from lcm_subscribe on this instance.
        let code = unsafe { ffi::lcm_unsubscribe(self.raw.as_ptr(), s.raw) };
        if code != 0 {
            return Err(Error::UnknownSubscription);
        }
        Ok(())
    }

    /// Sets how many received messages liblcm queues for this subscription
    /// before dropping (liblcm's default is 30; 0 = unlimited).
    pub fn set_queue_capacity(&mut self, sub: &Subscription, messages: usize) -> Result<(), Error> {
        let s = self
            .subs
            .iter()
            .find(|s| s.id == sub.id)
            .ok_or(Error::UnknownSubscription)?;
        let n = c_int::try_from(messages).unwrap_or(c_int::MAX);
        // SAFETY: `s.raw` came from lcm_subscribe on this instance.
        let code = unsafe { ffi::lcm_subscription_set_queue_capacity(s.raw, n) };
        if code != 0 {
            return Err(Error::UnknownSubscription);
        }
        Ok(())
    }

    /// The descriptor that becomes readable when a message is waiting.
    pub fn fileno(&self) -> RawFd {
        // SAFETY: valid instance.
        unsafe { ffi::lcm_get_fileno(self.raw.as_ptr()) }
    }

    /// Blocks until one message has been handled.
    pub fn handle(&mut self) -> Result<(), Error> {
        // SAFETY: valid instance; handlers run inside, on this thread.
        let code = unsafe { ffi::lcm_handle(self.raw.as_ptr()) };
        self.resume_panics();
        if code != 0 {
            return Err(Error::Handle { code });
        }
        Ok(())
    }

    /// Waits up to `timeout` for one message; `Ok(true)` if one was
    /// handled, `Ok(false)` on timeout. `Duration::ZERO` polls.
    pub fn handle_timeout(&mut self, timeout: Duration) -> Result<bool, Error> {
        let ms = c_int::try_from(timeout.as_millis()).unwrap_or(c_int::MAX);
        // SAFETY: valid instance; handlers run inside, on this thread.
        let code = unsafe { ffi::lcm_handle_timeout(self.raw.as_ptr(), ms) };
        self.resume_panics();
        match code {
            c if c > 0 => Ok(true),
            0 => Ok(false),
            c => Err(Error::Handle { code: c }),
        }
    }

    fn resume_panics(&mut self) {
        for s in &mut self.subs {
            if let Some(p) = s.slot.panic.take() {
                std::panic::resume_unwind(p);
            }
        }
    }
}

impl AsRawFd for Lcm {
    fn as_raw_fd(&self) -> RawFd {
        self.fileno()
    }
}

impl fmt::Debug for Lcm {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Lcm")
            .field("url", &self.url)
            .field("subscriptions", &self.subs.len())
            .finish()
    }
}

impl Drop for Lcm {
    fn drop(&mut self) {
        // SAFETY: valid instance, destroyed once; subscriptions are freed by
        // lcm_destroy, after which the slots may drop.
        unsafe { ffi::lcm_destroy(self.raw.as_ptr()) };
        self.subs.clear();
    }
}
