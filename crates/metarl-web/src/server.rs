//! The HTTP side: the embedded page, and one WebSocket per tab driving a [`Session`].
//!
//! Bounds, so that one tab cannot starve the machine: at most `max_sessions` sessions at once
//! (further tabs are told the server is busy); each session computes for at most
//! [`SLICE`] per tick and sends at most [`SNAPSHOTS_PER_SECOND`] snapshots; control messages
//! are limited in size and rate. [`serve_blocking`] runs everything on one thread, so all
//! sessions together use at most one core.

use crate::protocol::{MAX_MESSAGE_BYTES, ServerMsg};
use crate::session::{Session, SessionLimits};
use axum::Router;
use axum::extract::State;
use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use metarl_core::{Error, Result};
use std::net::{IpAddr, SocketAddr};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};
use tokio::net::TcpListener;

/// Snapshots per second per session, at most.
pub const SNAPSHOTS_PER_SECOND: u32 = 20;
/// Compute time a session may use per tick (a tick is 1 / [`SNAPSHOTS_PER_SECOND`]).
pub const SLICE: Duration = Duration::from_millis(20);
/// Control messages per second a session accepts; more are rejected (and reported once).
pub const MAX_MESSAGES_PER_SECOND: u32 = 50;
/// Sessions at once unless told otherwise.
pub const DEFAULT_MAX_SESSIONS: usize = 8;

const INDEX_HTML: &str = include_str!("../assets/index.html");
const APP_JS: &str = include_str!("../assets/app.js");
const APP_CSS: &str = include_str!("../assets/app.css");

// Everything the page loads comes from this server: no CDN, no inline script.
const CSP: &str = "default-src 'none'; script-src 'self'; style-src 'self'; connect-src 'self'; \
                   img-src 'self' data:; base-uri 'none'; form-action 'none'; frame-ancestors 'none'";

/// How the server is configured.
#[derive(Clone, Copy, Debug)]
pub struct ServeOptions {
    /// Address to listen on (loopback unless told otherwise).
    pub host: IpAddr,
    /// Port; 0 picks a free one.
    pub port: u16,
    /// Sessions at once.
    pub max_sessions: usize,
}

impl Default for ServeOptions {
    fn default() -> Self {
        ServeOptions {
            host: IpAddr::from([127, 0, 0, 1]),
            port: 8000,
            max_sessions: DEFAULT_MAX_SESSIONS,
        }
    }
}

/// Parses `--host`: an IP address, or `localhost` for 127.0.0.1.
pub fn parse_host(text: &str) -> Result<IpAddr> {
    if text.eq_ignore_ascii_case("localhost") {
        return Ok(IpAddr::from([127, 0, 0, 1]));
    }
    text.parse().map_err(|_| {
        Error::invalid(
            "--host",
            format!("\"{text}\""),
            "an IP address such as 127.0.0.1, ::1 or 0.0.0.0, or localhost",
        )
    })
}

/// Writes a log line of the demo server to stderr.
pub fn log(line: &str) {
    eprintln!("[demo] {line}");
}

/// Shared server state.
struct App {
    max_sessions: usize,
    active: AtomicUsize,
    next_id: AtomicU64,
    // Bound to loopback: only loopback Host headers are served (defeats DNS rebinding).
    loopback_only: bool,
}

/// A slot among the `max_sessions`; freed when dropped, i.e. when the tab's socket ends.
struct Slot {
    app: Arc<App>,
    id: u64,
}

impl Drop for Slot {
    fn drop(&mut self) {
        let left = self.app.active.fetch_sub(1, Ordering::SeqCst) - 1;
        log(&format!("session {} closed ({left} open)", self.id));
    }
}

impl App {
    fn admit(self: &Arc<Self>) -> Option<Slot> {
        self.active
            .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |n| {
                (n < self.max_sessions).then_some(n + 1)
            })
            .ok()?;
        let id = self.next_id.fetch_add(1, Ordering::SeqCst);
        Some(Slot {
            app: Arc::clone(self),
            id,
        })
    }
}

/// The router: `/` (the page), `/app.js`, `/app.css`, `/ws` (the session socket).
pub fn router(opts: &ServeOptions) -> Router {
    let app = Arc::new(App {
        max_sessions: opts.max_sessions.max(1),
        active: AtomicUsize::new(0),
        next_id: AtomicU64::new(1),
        loopback_only: opts.host.is_loopback(),
    });
    Router::new()
        .route("/", get(index))
        .route("/app.js", get(app_js))
        .route("/app.css", get(app_css))
        .route("/ws", get(ws_upgrade))
        .fallback(not_found)
        .with_state(app)
}

/// Serves on an already bound listener until the process ends.
pub async fn serve(listener: TcpListener, opts: ServeOptions) -> Result<()> {
    axum::serve(listener, router(&opts))
        .await
        .map_err(|e| Error::Other(format!("demo server stopped: {e}")))
}

/// Binds, reports the address through `on_ready`, and serves on one thread until the process
/// ends. Warns loudly when the address is reachable from other machines.
pub fn serve_blocking(opts: ServeOptions, on_ready: impl FnOnce(SocketAddr)) -> Result<()> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| Error::Other(format!("cannot start the async runtime: {e}")))?;
    rt.block_on(async move {
        let want = SocketAddr::new(opts.host, opts.port);
        let listener = TcpListener::bind(want).await.map_err(|e| {
            let hint = if e.kind() == std::io::ErrorKind::AddrInUse { " (try another --port, or --port 0 for any free one)" } else { "" };
            Error::Other(format!("cannot listen on {want}: {e}{hint}"))
        })?;
        let addr = listener.local_addr().map_err(|e| Error::Other(format!("cannot read the bound address: {e}")))?;
        if !opts.host.is_loopback() {
            for line in [
                "WARNING: the demo server is NOT bound to localhost.",
                &format!("WARNING: listening on {addr}: anyone who can reach this machine can open the page and run up to {} learner sessions on it.", opts.max_sessions),
                "WARNING: there is no authentication. Use --host 127.0.0.1 to keep it local.",
            ] {
                log(line);
            }
        }
        on_ready(addr);
        serve(listener, opts).await
    })
}

fn asset(content_type: &'static str, body: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, content_type),
            (header::CONTENT_SECURITY_POLICY, CSP),
            (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        body,
    )
        .into_response()
}

async fn index(State(app): State<Arc<App>>, headers: HeaderMap) -> Response {
    match check_host(&app, &headers) {
        Ok(()) => asset("text/html; charset=utf-8", INDEX_HTML),
        Err(r) => r,
    }
}

async fn app_js(State(app): State<Arc<App>>, headers: HeaderMap) -> Response {
    match check_host(&app, &headers) {
        Ok(()) => asset("text/javascript; charset=utf-8", APP_JS),
        Err(r) => r,
    }
}

async fn app_css(State(app): State<Arc<App>>, headers: HeaderMap) -> Response {
    match check_host(&app, &headers) {
        Ok(()) => asset("text/css; charset=utf-8", APP_CSS),
        Err(r) => r,
    }
}

async fn not_found() -> Response {
    (
        StatusCode::NOT_FOUND,
        "not found: the demo serves /, /app.js, /app.css and /ws\n",
    )
        .into_response()
}

fn forbidden(why: String) -> Response {
    log(&format!("refused a request: {why}"));
    (StatusCode::FORBIDDEN, format!("{why}\n")).into_response()
}

fn header_str(headers: &HeaderMap, name: header::HeaderName) -> Option<&str> {
    headers
        .get(name)
        .and_then(|v: &HeaderValue| v.to_str().ok())
}

/// The host name of a `Host` header value (`[::1]:80` -> `[::1]`, `a:80` -> `a`).
fn host_name(authority: &str) -> &str {
    if authority.starts_with('[') {
        authority.split_inclusive(']').next().unwrap_or(authority)
    } else {
        authority.split(':').next().unwrap_or(authority)
    }
}

fn check_host(app: &App, headers: &HeaderMap) -> std::result::Result<(), Response> {
    if !app.loopback_only {
        return Ok(());
    }
    let host = header_str(headers, header::HOST).unwrap_or("");
    let name = host_name(host).to_ascii_lowercase();
    if matches!(name.as_str(), "127.0.0.1" | "localhost" | "[::1]") {
        Ok(())
    } else {
        Err(forbidden(format!(
            "unexpected Host header \"{host}\": this server is bound to localhost; open it as http://127.0.0.1:<port>/"
        )))
    }
}

/// Browsers send `Origin` with WebSocket handshakes: only pages from this server may open a
/// session (another site open in the same browser must not drive or exhaust the learners).
fn check_origin(headers: &HeaderMap) -> std::result::Result<(), Response> {
    let Some(origin) = header_str(headers, header::ORIGIN) else {
        return Ok(()); // not a browser: nothing to protect against
    };
    let host = header_str(headers, header::HOST).unwrap_or("");
    let authority = origin.split_once("://").map_or("", |(_, rest)| rest);
    if !host.is_empty() && authority.eq_ignore_ascii_case(host) {
        Ok(())
    } else {
        Err(forbidden(format!(
            "WebSocket from origin \"{origin}\" refused: only pages served by this server may connect"
        )))
    }
}

async fn ws_upgrade(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    ws: WebSocketUpgrade,
) -> Response {
    if let Err(r) = check_host(&app, &headers).and_then(|()| check_origin(&headers)) {
        return r;
    }
    // The transport limit is well above the protocol's, so that an oversized message gets a
    // readable error from the session instead of a dropped connection.
    ws.max_message_size(16 * MAX_MESSAGE_BYTES)
        .max_frame_size(16 * MAX_MESSAGE_BYTES)
        .on_upgrade(move |socket| run_session(socket, app))
}

async fn send(socket: &mut WebSocket, msg: &ServerMsg) -> bool {
    socket
        .send(Message::Text(msg.to_json().into()))
        .await
        .is_ok()
}

/// Counts messages per one-second window.
struct RateLimit {
    window: Instant,
    count: u32,
}

impl RateLimit {
    /// Whether one more message fits; `Err(true)` the first time one does not in a window.
    fn take(&mut self, now: Instant) -> std::result::Result<(), bool> {
        if now.duration_since(self.window) >= Duration::from_secs(1) {
            self.window = now;
            self.count = 0;
        }
        self.count += 1;
        if self.count <= MAX_MESSAGES_PER_SECOND {
            Ok(())
        } else {
            Err(self.count == MAX_MESSAGES_PER_SECOND + 1)
        }
    }
}

/// One tab's socket from admission to its end: refused when every slot is taken; else the
/// session starts, greets the page, and is then driven by the page's messages and the
/// snapshot clock (whichever is ready first, each time round) until the tab goes away.
async fn run_session(mut socket: WebSocket, app: Arc<App>) {
    let Some(slot) = app.admit() else {
        refuse_busy(&mut socket, &app).await;
        return;
    };
    let Some(mut session) = open_session(&mut socket, &app, &slot).await else {
        return;
    };
    let period = Duration::from_secs(1) / SNAPSHOTS_PER_SECOND;
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut last = Instant::now();
    let mut rate = RateLimit {
        window: last,
        count: 0,
    };
    loop {
        tokio::select! {
            incoming = socket.recv() => {
                let replies = match on_incoming(incoming, &mut rate, &mut session, slot.id) {
                    Incoming::End => break,
                    Incoming::Close(frame) => {
                        let _ = socket.send(Message::Close(Some(frame))).await;
                        break;
                    }
                    Incoming::Ignore => continue,
                    Incoming::Reply(replies) => replies,
                };
                for msg in &replies {
                    if !send(&mut socket, msg).await {
                        return;
                    }
                }
            }
            _ = tick.tick() => {
                let now = Instant::now();
                let dt = now.duration_since(last);
                last = now;
                if session.advance(dt, now + SLICE) && !send(&mut socket, &ServerMsg::Snapshot(session.snapshot())).await {
                    return;
                }
            }
        }
    }
    drop(slot);
}

/// Tells a tab that arrived while every slot was taken why, and closes its socket with
/// "try again later" (1013).
async fn refuse_busy(socket: &mut WebSocket, app: &App) {
    let message = format!(
        "the server is busy: {} sessions are open, the limit (--max-sessions). Close another tab and reload.",
        app.max_sessions
    );
    log(&format!("refused a session: {} open", app.max_sessions));
    let _ = send(socket, &ServerMsg::Error { message }).await;
    let close = CloseFrame {
        code: 1013,
        reason: "too many sessions".into(),
    };
    let _ = socket.send(Message::Close(Some(close))).await;
}

/// Starts the session of an admitted tab and sends its greeting. `None` when it cannot start
/// (the tab is told why) or the tab is gone before the greeting is out.
async fn open_session(socket: &mut WebSocket, app: &App, slot: &Slot) -> Option<Session> {
    let limits = SessionLimits {
        max_sessions: app.max_sessions,
        snapshots_per_second: SNAPSHOTS_PER_SECOND,
    };
    let session = match Session::new(slot.id, limits) {
        Ok(s) => s,
        Err(e) => {
            log(&format!("session {}: cannot start: {e}", slot.id));
            let _ = send(
                socket,
                &ServerMsg::Error {
                    message: format!("cannot start a session: {e}"),
                },
            )
            .await;
            return None;
        }
    };
    log(&format!(
        "session {} opened ({} of at most {} open)",
        slot.id,
        app.active.load(Ordering::SeqCst),
        app.max_sessions
    ));
    for msg in session.greeting() {
        if !send(socket, &msg).await {
            return None;
        }
    }
    Some(session)
}

/// What the session loop does with one event of the socket.
enum Incoming {
    /// The tab closed the socket, or the connection broke.
    End,
    /// Nothing to answer: a ping or pong (the transport answers pings itself), or a message
    /// dropped by the rate limit after it was reported.
    Ignore,
    /// Messages for the tab.
    Reply(Vec<ServerMsg>),
    /// The tab sent a frame the transport refuses: close with this code and reason.
    Close(CloseFrame),
}

/// The close frame for input the transport itself refuses, as RFC 6455 numbers them: 1009
/// for a message over the transport's size limit, 1007 for a text frame that is not UTF-8.
/// Other connection errors (a reset, a protocol violation) just end the session.
fn refusal(e: axum::Error) -> Option<CloseFrame> {
    let inner = e.into_inner();
    match inner.downcast_ref::<tungstenite::Error>()? {
        tungstenite::Error::Capacity(_) => Some(CloseFrame {
            code: 1009,
            reason: format!(
                "message too big: at most {} bytes are read",
                16 * MAX_MESSAGE_BYTES
            )
            .into(),
        }),
        tungstenite::Error::Utf8(_) => Some(CloseFrame {
            code: 1007,
            reason: "text message is not valid UTF-8".into(),
        }),
        _ => None,
    }
}

/// Handles one event of session `id`'s socket, per kind of message: JSON text goes to the
/// session (within the rate limit), binary is refused, control frames end or are ignored.
/// A refused message is answered with the reason and the current settings.
fn on_incoming(
    incoming: Option<std::result::Result<Message, axum::Error>>,
    rate: &mut RateLimit,
    session: &mut Session,
    id: u64,
) -> Incoming {
    let replies = match incoming {
        None | Some(Ok(Message::Close(_))) => return Incoming::End,
        Some(Err(e)) => {
            log(&format!("session {id}: connection error: {e}"));
            return refusal(e).map_or(Incoming::End, Incoming::Close);
        }
        Some(Ok(Message::Ping(_) | Message::Pong(_))) => return Incoming::Ignore,
        Some(Ok(Message::Binary(b))) => Err(Error::Usage(format!(
            "binary message of {} bytes rejected: send JSON text",
            b.len()
        ))),
        Some(Ok(Message::Text(text))) => match rate.take(Instant::now()) {
            Ok(()) => session.handle_text(text.as_str()),
            Err(true) => Err(Error::Usage(format!(
                "too many messages: at most {MAX_MESSAGES_PER_SECOND} per second are accepted; the rest of this second's are dropped"
            ))),
            Err(false) => return Incoming::Ignore,
        },
    };
    Incoming::Reply(match replies {
        Ok(r) => r,
        Err(e) => {
            log(&format!("session {id}: rejected a message: {e}"));
            // The settings go along so the page can put its controls back.
            vec![
                ServerMsg::Error {
                    message: e.to_string(),
                },
                ServerMsg::Settings(session.settings().clone()),
            ]
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn host_names_are_split_from_ports() {
        assert_eq!(host_name("127.0.0.1:8000"), "127.0.0.1");
        assert_eq!(host_name("[::1]:8000"), "[::1]");
        assert_eq!(host_name("localhost"), "localhost");
    }

    #[test]
    fn hosts_parse() {
        assert!(parse_host("localhost").is_ok_and(|h| h.is_loopback()));
        assert!(parse_host("0.0.0.0").is_ok_and(|h| !h.is_loopback()));
        let e = parse_host("example.com").unwrap_err().to_string();
        assert!(e.contains("example.com") && e.contains("IP address"), "{e}");
    }

    #[test]
    fn rate_limit_reports_once_per_window() {
        let t0 = Instant::now();
        let mut r = RateLimit {
            window: t0,
            count: 0,
        };
        for _ in 0..MAX_MESSAGES_PER_SECOND {
            assert_eq!(r.take(t0), Ok(()));
        }
        assert_eq!(r.take(t0), Err(true));
        assert_eq!(r.take(t0), Err(false));
        assert_eq!(r.take(t0 + Duration::from_secs(1)), Ok(()));
    }
}
