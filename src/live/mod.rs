//! `pericloth live`: the simulation runs continuously in its own thread and is shown in a
//! browser page served on loopback, where the mouse grabs and drags the cloth (paper §7.3,
//! Fig. 11).
//!
//! Threads: the simulation ([`session::Session`], paced to wall-clock time when it is faster
//! than real time) publishes the newest frame after every step into one slot; each page's
//! connection sends the newest frame it has not sent when its socket is free, so frames are
//! never queued behind a slow viewer. Pages' messages ([`protocol`]) become [`protocol::Input`]s
//! on a bounded channel, applied at the next step boundary. A grab is a spring
//! ([`crate::solver::attachment`]), a force of the step's equations: the vertex stays free, so
//! the CCD and the barrier keep the no-intersection guarantee while it is dragged.
//!
//! Security ([`http`]): loopback only unless `--bind` says otherwise; a random token in the
//! printed address that the page and the socket must present; `Host` and `Origin` checked; the
//! WebSocket's message and frame sizes limited to [`protocol::MAX_MESSAGE_BYTES`]; every message
//! validated, and a bad one closes its connection with a logged reason. Several pages may be
//! open: each gets its own view (camera, its own grab) of the same simulation.

pub mod http;
pub mod protocol;
pub mod session;

use crate::error::{Error, Result};
use crate::export::{animation, html, Animation};
use crate::math::Real;
use crate::render::{Bounds, View};
use protocol::{ClientMessage, FrameHeader, Input, Limits};
use serde_json::json;
use session::Session;
use std::net::{IpAddr, SocketAddr, TcpListener, TcpStream};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tungstenite::protocol::frame::coding::CloseCode;
use tungstenite::protocol::{CloseFrame, Role, WebSocketConfig};
use tungstenite::{Message, WebSocket};

/// The page.
const PAGE: &str = include_str!("live.html");

/// Pages connected at once; more are refused with 503.
pub const MAX_CONNECTIONS: usize = 8;

/// Inputs waiting for the simulation; a page that floods the channel has its messages dropped.
const INPUT_QUEUE: usize = 256;

/// Standard gravity [m/s²] (the default grab stiffness's scale).
const STANDARD_GRAVITY: Real = 9.81;

/// Where the server's log lines go (connections, refusals with their reason, notices).
pub type Log = Arc<dyn Fn(&str) + Send + Sync>;

/// Options of `pericloth live`.
#[derive(Clone)]
pub struct LiveOptions {
    /// The address to listen on (loopback by default).
    pub bind: IpAddr,
    /// The port (0: any free one).
    pub port: u16,
    /// Write the session as a run directory plus `inputs.jsonl`.
    pub out: Option<PathBuf>,
    /// The grab spring's stiffness [N/m] (default: [`default_grab_stiffness`]).
    pub grab_stiffness: Option<Real>,
    /// The worker threads the simulation runs inside (`install`, so that its parallel loops
    /// start on a worker).
    pub pool: Arc<rayon::ThreadPool>,
    /// The log.
    pub log: Log,
}

/// What a session did, measured on the server side.
#[derive(Clone, Debug, Default)]
pub struct LiveSummary {
    /// Time steps taken.
    pub steps: u64,
    /// Wall-clock seconds the simulation was playing.
    pub playing_seconds: Real,
    /// Steps taken while playing.
    pub playing_steps: u64,
    /// Simulated seconds covered while playing.
    pub playing_simulated: Real,
    /// Milliseconds from the receipt of each drag or grab message to the first frame sent
    /// that includes it.
    pub input_delays_ms: Vec<Real>,
    /// Frames written to `--out` after frame 0.
    pub frames: usize,
}

impl LiveSummary {
    /// Simulated frames of `1/frame_rate` s per wall-clock second while playing (stepping
    /// only: waits for the wall clock and pauses are left out).
    pub fn frames_per_second(&self, frame_rate: Real) -> Real {
        self.playing_simulated * frame_rate / self.playing_seconds.max(1e-9)
    }
}

/// The default grab stiffness: the free vertices' weight held with a stretch of 1 % of the
/// membranes' size, `k = M g₀ / (0.01 L)` (`L` the diagonal of their rest bounding box).
pub fn default_grab_stiffness(session: &Session) -> Real {
    let model = &session.model;
    let free = (0..model.vertex_count()).filter(|&i| !model.kinematic[i]);
    let mass: Real = free.map(|i| model.masses[i]).sum();
    let rest = Bounds::of(&model.rest_positions);
    let size = (rest.max - rest.min).length().max(1e-3);
    mass * STANDARD_GRAVITY / (0.01 * size)
}

/// The newest frame and what the connections need to send it.
struct Published {
    bytes: tungstenite::Bytes,
    sequence: u32,
    /// Receipt of the newest grab or drag this frame is the first to include.
    input_received: Option<Instant>,
    delay_taken: AtomicBool,
}

/// What the threads share.
struct Shared {
    stop: Arc<AtomicBool>,
    latest: Mutex<Arc<Published>>,
    notices: Mutex<Vec<String>>,
    controls: Mutex<serde_json::Value>,
    delays: Mutex<Vec<Real>>,
    inputs: SyncSender<(Input, Instant)>,
    expect: http::Expect,
    hello: serde_json::Value,
    page: String,
    limits: Limits,
    stiffness: Real,
    connections: AtomicUsize,
    next_client: AtomicU64,
    log: Log,
}

impl Shared {
    fn log(&self, line: String) {
        (self.log)(&line);
    }

    fn notice(&self, message: String) {
        self.log(message.clone());
        if let Ok(mut n) = self.notices.lock() {
            n.push(message);
        }
    }
}

/// Runs a live session of `scene` (as `run` takes it, with `overrides`) until `stop` is set;
/// `ready` gets the page's address (with its token) once the server listens.
pub fn serve(
    scene: &str,
    overrides: &[String],
    options: &LiveOptions,
    stop: Arc<AtomicBool>,
    ready: &mut dyn FnMut(&str),
    warn: &mut dyn FnMut(String),
) -> Result<LiveSummary> {
    let session = Session::start(scene, overrides, options.out.as_deref(), warn)?;
    let stiffness = options
        .grab_stiffness
        .unwrap_or_else(|| default_grab_stiffness(&session));
    if !(stiffness.is_finite() && stiffness > 0.0) {
        return Err(Error::Scene(format!(
            "--grab-stiffness must be > 0 N/m, got {stiffness}"
        )));
    }
    let listener = TcpListener::bind((options.bind, options.port)).map_err(|e| {
        Error::Scene(format!(
            "cannot listen on {}:{}: {e}",
            options.bind, options.port
        ))
    })?;
    let addr = listener
        .local_addr()
        .map_err(|e| Error::Scene(format!("the server's address: {e}")))?;
    listener
        .set_nonblocking(true)
        .map_err(|e| Error::Scene(format!("the server's socket: {e}")))?;
    let token = new_token()?;
    let (hello, drawn) = hello_of(&session, stiffness);
    let (inputs, receiver) = std::sync::mpsc::sync_channel(INPUT_QUEUE);
    let limits = limits_of(&session);
    let shared = Arc::new(Shared {
        stop: stop.clone(),
        latest: Mutex::new(Arc::new(Published {
            bytes: publish_bytes(&session, &drawn, 0, 0.0, false).into(),
            sequence: 0,
            input_received: None,
            delay_taken: AtomicBool::new(true),
        })),
        notices: Mutex::new(Vec::new()),
        controls: Mutex::new(controls_of(&session)),
        delays: Mutex::new(Vec::new()),
        inputs,
        expect: http::Expect {
            hosts: hosts_of(addr),
            token: token.clone(),
        },
        hello,
        page: PAGE.replacen("__PERICLOTH_CORE__", html::VIEWER_CORE, 1),
        limits,
        stiffness,
        connections: AtomicUsize::new(0),
        next_client: AtomicU64::new(1),
        log: options.log.clone(),
    });
    let url = format!("http://{}/?token={token}", url_host(addr));
    let pool = options.pool.clone();
    let simulation = {
        let shared = shared.clone();
        std::thread::Builder::new()
            .name("simulation".into())
            .spawn(move || pool.install(|| simulate(session, receiver, &shared, &drawn)))
            .map_err(|e| Error::Scene(format!("cannot start the simulation thread: {e}")))?
    };
    ready(&url);
    while !stop.load(Ordering::Relaxed) && !simulation.is_finished() {
        match listener.accept() {
            Ok((stream, peer)) => accept(stream, peer, &shared),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(20));
            }
            Err(e) => shared.log(format!("accept: {e}")),
        }
    }
    stop.store(true, Ordering::SeqCst);
    let mut summary = simulation
        .join()
        .map_err(|_| Error::Scene("the simulation thread panicked".into()))??;
    summary.input_delays_ms = shared.delays.lock().map(|d| d.clone()).unwrap_or_default();
    Ok(summary)
}

/// 128 random bits as hex.
fn new_token() -> Result<String> {
    let mut bytes = [0u8; 16];
    getrandom::fill(&mut bytes)
        .map_err(|e| Error::Scene(format!("no random numbers for the session token: {e}")))?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

/// The `Host` values that name this server: its address, and `localhost` on loopback; none
/// (any) when it listens on every interface.
fn hosts_of(addr: SocketAddr) -> Vec<String> {
    let port = addr.port();
    if addr.ip().is_unspecified() {
        return Vec::new();
    }
    let mut hosts = vec![format!("{}:{port}", url_host_ip(addr.ip()))];
    if addr.ip().is_loopback() {
        hosts.push(format!("localhost:{port}"));
    }
    hosts
}

fn url_host_ip(ip: IpAddr) -> String {
    match ip {
        IpAddr::V4(v4) => v4.to_string(),
        IpAddr::V6(v6) => format!("[{v6}]"),
    }
}

fn url_host(addr: SocketAddr) -> String {
    let ip = if addr.ip().is_unspecified() {
        IpAddr::from([127, 0, 0, 1])
    } else {
        addr.ip()
    };
    format!("{}:{}", url_host_ip(ip), addr.port())
}

fn limits_of(session: &Session) -> Limits {
    let p = &session.state.positions;
    let bounds = Bounds::of(p);
    Limits {
        vertices: p.len(),
        reach: 10.0 * bounds.radius().max(0.1),
        center: bounds.center(),
    }
}

fn controls_of(session: &Session) -> serde_json::Value {
    let mut controls = serde_json::Map::new();
    for key in protocol::LIVE_KEYS {
        if let Some(v) = session.value_of(key) {
            controls.insert(key.into(), json!(v));
        }
    }
    serde_json::Value::Object(controls)
}

/// The page's first message: the mesh, obstacles and camera as the HTML viewer has them
/// ([`html::data`]), the pinned vertices, the controls; with the indices of the drawn
/// obstacles, whose placements each frame carries.
fn hello_of(session: &Session, stiffness: Real) -> (serde_json::Value, Vec<usize>) {
    let scene = &session.loaded.scene;
    let (anim, drawn): (Animation, Vec<usize>) = Animation::snapshot(
        &scene.name,
        &session.triangles,
        &session.state.positions,
        &session.model.obstacles,
        scene.camera.as_ref().map(View::from_scene),
        session.time(),
    );
    let pinned: Vec<u8> = session.model.kinematic.iter().map(|&k| k as u8).collect();
    let hello = json!({
        "type": "hello",
        "scene": html::data(&anim),
        "pinned": crate::export::base64::encode(&pinned),
        "timeStep": session.time_step(),
        "stepsPerFrame": session.steps_per_frame(),
        "frameRate": scene.output.frame_rate,
        "grabStiffness": stiffness,
        "keys": protocol::LIVE_KEYS,
        "maxMessage": protocol::MAX_MESSAGE_BYTES,
    });
    (hello, drawn)
}

fn publish_bytes(
    session: &Session,
    drawn: &[usize],
    sequence: u32,
    steps_per_second: Real,
    playing: bool,
) -> Vec<u8> {
    let t = session.time();
    let placements: Vec<[f32; 7]> = drawn
        .iter()
        .map(|&k| {
            let r = animation::placement(&session.model.obstacles[k], t);
            let [x, y, z] = r.translation;
            let [a, b, c, d] = r.rotation;
            [x, y, z, a, b, c, d]
        })
        .collect();
    let report = session.last_report;
    let header = FrameHeader {
        sequence,
        time: t,
        steps_per_second: steps_per_second as f32,
        force_residual: report.map_or(0.0, |r| r.force_residual) as f32,
        contact_pairs: report.map_or(0, |r| r.contact_pairs) as u32,
        playing,
        steps: session.steps as u32,
        grabs: session.grab_count() as u32,
    };
    protocol::encode_frame(&header, &session.state.positions, &placements)
}

/// The simulation thread: inputs at step boundaries, steps paced to wall-clock time, a frame
/// published after every step (and after every change while paused).
fn simulate(
    mut session: Session,
    inputs: Receiver<(Input, Instant)>,
    shared: &Shared,
    drawn: &[usize],
) -> Result<LiveSummary> {
    let mut summary = LiveSummary::default();
    let (mut playing, mut pending) = (true, 0usize);
    let mut anchor = (Instant::now(), session.time());
    let mut sequence = 0u32;
    let mut input_received: Option<Instant> = None;
    let mut rate = (Instant::now(), session.steps, 0.0);
    while !shared.stop.load(Ordering::Relaxed) {
        let idle = !playing && pending == 0;
        let mut changed = false;
        let first = if idle {
            match inputs.recv_timeout(Duration::from_millis(30)) {
                Ok(x) => Some(x),
                Err(RecvTimeoutError::Timeout) => None,
                Err(RecvTimeoutError::Disconnected) => break,
            }
        } else {
            inputs.try_recv().ok()
        };
        for (input, received) in first
            .into_iter()
            .chain(std::iter::from_fn(|| inputs.try_recv().ok()))
        {
            if let Err(e) = session.apply(&input) {
                shared.notice(format!("not applied: {e}"));
                continue;
            }
            changed = true;
            match input {
                Input::Play if !playing => {
                    playing = true;
                    anchor = (Instant::now(), session.time());
                }
                Input::Pause => playing = false,
                Input::Step if !playing => pending += 1,
                Input::Reset => anchor = (Instant::now(), session.time()),
                Input::Grab { .. } | Input::Drag { .. } => input_received = Some(received),
                Input::Set { ref key, value } => {
                    shared.notice(format!("{key} = {value}"));
                    if let Ok(mut c) = shared.controls.lock() {
                        *c = controls_of(&session);
                    }
                }
                _ => {}
            }
        }
        let stepping = pending > 0 || playing;
        if stepping {
            if playing && pending == 0 {
                // never ahead of the wall clock; when behind, show what is reached (no catching up)
                let ahead = (session.time() - anchor.1) - anchor.0.elapsed().as_secs_f64();
                if ahead > 0.0 {
                    std::thread::sleep(Duration::from_secs_f64(ahead.min(0.01)));
                    continue;
                }
                if ahead < -0.1 {
                    anchor = (Instant::now(), session.time());
                }
            }
            let (clock, t0) = (Instant::now(), session.time());
            match session.step() {
                Ok(_) => {}
                Err(e) => {
                    shared.notice(format!("the simulation stopped: {e} (reset to go on)"));
                    playing = false;
                    pending = 0;
                    continue;
                }
            }
            if playing && pending == 0 {
                summary.playing_seconds += clock.elapsed().as_secs_f64();
                summary.playing_steps += 1;
                summary.playing_simulated += session.time() - t0;
            }
            pending = pending.saturating_sub(1);
        } else if !changed {
            continue;
        }
        let now = Instant::now();
        let window = now.duration_since(rate.0).as_secs_f64();
        if window >= 0.5 {
            rate = (
                now,
                session.steps,
                (session.steps - rate.1) as Real / window,
            );
        }
        sequence = sequence.wrapping_add(1);
        let published = Published {
            bytes: publish_bytes(&session, drawn, sequence, rate.2, playing).into(),
            sequence,
            input_received: input_received.take(),
            delay_taken: AtomicBool::new(false),
        };
        if let Ok(mut latest) = shared.latest.lock() {
            *latest = Arc::new(published);
        }
    }
    summary.steps = session.steps;
    summary.frames = session.frames;
    session.finish()?;
    Ok(summary)
}

/// Hands a new connection to its own thread, or refuses it when too many are open.
fn accept(mut stream: TcpStream, peer: SocketAddr, shared: &Arc<Shared>) {
    let _ = stream.set_nonblocking(false);
    if shared.connections.fetch_add(1, Ordering::SeqCst) >= MAX_CONNECTIONS {
        shared.connections.fetch_sub(1, Ordering::SeqCst);
        let refusal = http::Refusal {
            status: "503 Service Unavailable",
            reason: format!("more than {MAX_CONNECTIONS} connections"),
        };
        shared.log(format!(
            "{peer}: refused ({}): {}",
            refusal.status, refusal.reason
        ));
        // take what the client sent first: closing on unread data would reset the connection
        // before the answer is read
        let _ = stream.set_read_timeout(Some(Duration::from_millis(100)));
        let _ = std::io::Read::read(&mut stream, &mut [0u8; http::MAX_REQUEST_BYTES]);
        http::answer_refusal(&mut stream, &refusal);
        return;
    }
    let own = shared.clone();
    let spawned = std::thread::Builder::new()
        .name(format!("live {peer}"))
        .spawn(move || {
            connection(stream, peer, &own);
            own.connections.fetch_sub(1, Ordering::SeqCst);
        });
    if let Err(e) = spawned {
        shared.connections.fetch_sub(1, Ordering::SeqCst);
        shared.log(format!("{peer}: cannot start a thread: {e}"));
    }
}

fn connection(mut stream: TcpStream, peer: SocketAddr, shared: &Shared) {
    match http::read_request(&mut stream, &shared.expect) {
        Err(refusal) => {
            shared.log(format!(
                "{peer}: refused ({}): {}",
                refusal.status, refusal.reason
            ));
            http::answer_refusal(&mut stream, &refusal);
        }
        Ok(http::Request::Page) => {
            if let Err(e) = http::answer_page(&mut stream, &shared.page) {
                shared.log(format!("{peer}: sending the page: {e}"));
            }
        }
        Ok(http::Request::Socket { key, rest }) => {
            if let Err(e) = http::answer_upgrade(&mut stream, &key) {
                shared.log(format!("{peer}: upgrade: {e}"));
                return;
            }
            let config = WebSocketConfig::default()
                .max_message_size(Some(protocol::MAX_MESSAGE_BYTES))
                .max_frame_size(Some(protocol::MAX_MESSAGE_BYTES));
            let _ = stream.set_read_timeout(Some(Duration::from_millis(5)));
            let _ = stream.set_write_timeout(Some(Duration::from_secs(5)));
            let ws = WebSocket::from_partially_read(stream, rest, Role::Server, Some(config));
            let client = shared.next_client.fetch_add(1, Ordering::SeqCst);
            shared.log(format!("{peer}: page {client} connected"));
            let reason = socket(ws, client, shared);
            shared.log(format!("{peer}: page {client} closed: {reason}"));
            // a page that goes lets go
            let _ = shared
                .inputs
                .try_send((Input::Release { client }, Instant::now()));
        }
    }
}

/// A read that found nothing before the socket's timeout (the next loop tries again).
fn waiting(e: &tungstenite::Error) -> bool {
    matches!(e, tungstenite::Error::Io(e) if matches!(
        e.kind(),
        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
    ))
}

/// Closes `ws` with `code` and `reason` (logged by the caller).
fn close(ws: &mut WebSocket<TcpStream>, code: CloseCode, reason: &str) {
    let mut short = reason.to_string();
    while short.len() > 120 {
        short.pop();
    }
    let _ = ws.close(Some(CloseFrame {
        code,
        reason: short.into(),
    }));
    // let the close frame go out and the client answer it
    let until = Instant::now() + Duration::from_millis(500);
    while Instant::now() < until {
        match ws.read() {
            Ok(_) => {}
            Err(e) if waiting(&e) => {}
            Err(_) => break,
        }
    }
}

/// One page's socket until it ends; returns why it ended.
fn socket(mut ws: WebSocket<TcpStream>, client: u64, shared: &Shared) -> String {
    let mut hello = shared.hello.clone();
    hello["client"] = json!(client);
    if let Ok(c) = shared.controls.lock() {
        hello["controls"] = c.clone();
    }
    if let Err(e) = ws.send(Message::text(hello.to_string())) {
        return format!("sending the hello: {e}");
    }
    let mut sent = u32::MAX;
    let mut notices_seen = shared.notices.lock().map_or(0, |n| n.len());
    loop {
        if shared.stop.load(Ordering::Relaxed) {
            close(&mut ws, CloseCode::Away, "the session ended");
            return "the session ended".into();
        }
        let notices: Vec<String> = shared
            .notices
            .lock()
            .map(|n| n[notices_seen.min(n.len())..].to_vec())
            .unwrap_or_default();
        notices_seen += notices.len();
        for n in notices {
            let text = json!({"type": "notice", "message": n}).to_string();
            if let Err(e) = ws.send(Message::text(text)) {
                return format!("sending: {e}");
            }
        }
        let latest = shared.latest.lock().map(|l| l.clone());
        if let Ok(frame) = latest {
            if frame.sequence != sent {
                if let Err(e) = ws.send(Message::Binary(frame.bytes.clone())) {
                    return format!("sending: {e}");
                }
                sent = frame.sequence;
                if let Some(t) = frame.input_received {
                    if !frame.delay_taken.swap(true, Ordering::SeqCst) {
                        if let Ok(mut d) = shared.delays.lock() {
                            d.push(t.elapsed().as_secs_f64() * 1e3);
                        }
                    }
                }
            }
        }
        match ws.read() {
            Ok(Message::Text(text)) => {
                let input = protocol::parse_client_message(text.as_str(), &shared.limits)
                    .map(|m| input_of(m, client, shared.stiffness));
                match input {
                    Ok(input) => match shared.inputs.try_send((input, Instant::now())) {
                        Ok(()) => {}
                        Err(TrySendError::Full(_)) => shared.log(format!(
                            "page {client}: input dropped (the simulation is busy)"
                        )),
                        Err(TrySendError::Disconnected(_)) => return "the session ended".into(),
                    },
                    Err(reason) => {
                        close(&mut ws, CloseCode::Policy, &reason);
                        return format!("bad message: {reason}");
                    }
                }
            }
            Ok(Message::Binary(_)) => {
                let reason = "binary messages are not accepted";
                close(&mut ws, CloseCode::Unsupported, reason);
                return format!("bad message: {reason}");
            }
            Ok(_) => {}
            Err(e) if waiting(&e) => {}
            Err(tungstenite::Error::Capacity(e)) => {
                let reason = format!("message too large: {e}");
                close(&mut ws, CloseCode::Size, &reason);
                return format!("bad message: {reason}");
            }
            Err(tungstenite::Error::Protocol(e)) => {
                let reason = format!("protocol violation: {e}");
                close(&mut ws, CloseCode::Protocol, &reason);
                return format!("bad message: {reason}");
            }
            Err(tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed) => {
                return "closed by the page".into()
            }
            Err(e) => return format!("socket error: {e}"),
        }
    }
}

fn input_of(message: ClientMessage, client: u64, stiffness: Real) -> Input {
    match message {
        ClientMessage::Play {} => Input::Play,
        ClientMessage::Pause {} => Input::Pause,
        ClientMessage::Step {} => Input::Step,
        ClientMessage::Reset {} => Input::Reset,
        ClientMessage::Set { key, value } => Input::Set { key, value },
        ClientMessage::Grab { vertex, target } => Input::Grab {
            client,
            vertex: vertex as usize,
            target,
            stiffness,
        },
        ClientMessage::Drag { target } => Input::Drag { client, target },
        ClientMessage::Release {} => Input::Release { client },
    }
}
