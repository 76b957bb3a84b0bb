//! `pericloth live`: the server against hostile clients, and the page in headless Chromium
//! driven through the DevTools protocol (grab and drag, pause, the recorded session replayed).

mod common;
use common::{chromium, chromium_available, cloth_pixels, kill_browser};
use pericloth::render::Image;
use serde_json::{json, Value};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket};

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pericloth-live-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A running `pericloth live`: the process, its page address, its log file.
struct Live {
    child: Child,
    url: String,
    log: PathBuf,
}

impl Live {
    fn start(dir: &Path, extra: &[&str]) -> Live {
        let log = dir.join("live.log");
        let mut child = Command::new(env!("CARGO_BIN_EXE_pericloth"))
            .args([
                "live",
                "cloth-over-ball",
                "--set",
                "quality=ci",
                "--port",
                "0",
                "--threads",
                "1",
            ])
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .unwrap();
        let mut line = String::new();
        BufReader::new(child.stdout.as_mut().unwrap())
            .read_line(&mut line)
            .unwrap();
        let url = line
            .trim()
            .strip_prefix("open ")
            .unwrap_or_else(|| panic!("no address printed: {line:?}"))
            .to_string();
        Live { child, url, log }
    }

    fn host(&self) -> String {
        self.url["http://".len()..]
            .split('/')
            .next()
            .unwrap()
            .to_string()
    }

    fn token(&self) -> String {
        self.url.split("token=").nth(1).unwrap().to_string()
    }

    fn alive(&mut self) -> bool {
        self.child.try_wait().unwrap().is_none()
    }

    /// Ctrl-C, and what it printed.
    fn stop(mut self) -> String {
        let pid = self.child.id().to_string();
        Command::new("kill").args(["-INT", &pid]).status().unwrap();
        let deadline = Instant::now() + Duration::from_secs(60);
        while self.alive() {
            assert!(Instant::now() < deadline, "live did not stop on SIGINT");
            std::thread::sleep(Duration::from_millis(50));
        }
        let mut out = String::new();
        self.child
            .stdout
            .take()
            .unwrap()
            .read_to_string(&mut out)
            .unwrap();
        assert!(
            self.child.wait().unwrap().success(),
            "live failed: {}",
            self.log()
        );
        out
    }

    fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Live {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

type Socket = WebSocket<tungstenite::stream::MaybeTlsStream<TcpStream>>;

fn connect(live: &Live, token: &str, origin: &str) -> Result<Socket, tungstenite::Error> {
    let url = format!("ws://{}/ws?token={token}", live.host());
    let mut request = url.into_client_request().unwrap();
    request
        .headers_mut()
        .insert("Origin", origin.parse().unwrap());
    tungstenite::connect(request).map(|(socket, _)| socket)
}

fn own_origin(live: &Live) -> String {
    format!("http://{}", live.host())
}

/// A good page's start: the hello, then binary frames with the magic and the vertex count.
fn good_client(live: &Live) -> Socket {
    let mut ws = connect(live, &live.token(), &own_origin(live)).expect("a good client");
    let hello: Value = match ws.read().unwrap() {
        Message::Text(t) => serde_json::from_str(t.as_str()).unwrap(),
        other => panic!("no hello: {other:?}"),
    };
    assert_eq!(hello["type"], "hello");
    let n = hello["scene"]["vertexCount"].as_u64().unwrap() as usize;
    loop {
        match ws.read().unwrap() {
            Message::Binary(b) => {
                assert_eq!(&b[0..4], b"PCLF");
                assert_eq!(u32::from_le_bytes(b[8..12].try_into().unwrap()) as usize, n);
                assert!(b.len() >= 48 + 12 * n);
                break;
            }
            Message::Text(_) => continue,
            other => panic!("unexpected {other:?}"),
        }
    }
    ws
}

/// Reads until the server closes; returns the close frame's reason.
fn closed_reason(ws: &mut Socket) -> String {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        assert!(Instant::now() < deadline, "the server did not close");
        match ws.read() {
            Ok(Message::Close(frame)) => {
                return frame.map(|f| f.reason.to_string()).unwrap_or_default()
            }
            Ok(_) => continue,
            Err(e) => return format!("connection ended: {e}"),
        }
    }
}

fn http_response(live: &Live, path: &str, host: &str) -> String {
    let mut s = TcpStream::connect(live.host()).unwrap();
    write!(s, "GET {path} HTTP/1.1\r\nHost: {host}\r\n\r\n").unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    text
}

fn http_status(live: &Live, path: &str, host: &str) -> String {
    let text = http_response(live, path, host);
    text.lines().next().unwrap_or("").to_string()
}

/// Each bad message closes its own connection with a reason; a wrong token or a foreign
/// origin is refused before the socket opens; the server keeps running and the next good
/// client gets its hello and frames.
#[test]
fn bad_messages_close_their_connection_and_the_server_goes_on() {
    let dir = temp_dir("hostile");
    let mut live = Live::start(&dir, &[]);
    let token = live.token();
    let host = live.host();
    // two pages at once: each its own view of the one simulation
    let (first, second) = (good_client(&live), good_client(&live));
    drop((first, second));
    let bad_texts = [
        (r#"{"type":"drag","target":[0.0,0.5]}"#, "malformed"),
        (r#"{"type":"drag","target":[NaN,0.5,0.0]}"#, "malformed"),
        (
            r#"{"type":"grab","vertex":1000000000,"target":[0,0.5,0]}"#,
            "out of range",
        ),
        (
            r#"{"type":"grab","vertex":0,"target":[1e30,0,0]}"#,
            "from the scene",
        ),
        (r#"{"type":"explode"}"#, "malformed"),
        (
            r#"{"type":"set","key":"solver.time_step","value":1}"#,
            "cannot be set",
        ),
    ];
    for (text, reason) in bad_texts {
        let mut ws = good_client(&live);
        ws.send(Message::text(text)).unwrap();
        let got = closed_reason(&mut ws);
        assert!(got.contains(reason), "{text}: closed with `{got}`");
        assert!(live.alive(), "the server died after {text}");
        drop(good_client(&live));
    }
    // oversized (over the 4 KiB message limit) and binary messages
    let mut ws = good_client(&live);
    ws.send(Message::text(format!(
        r#"{{"type":"pause","pad":"{}"}}"#,
        "x".repeat(10_000)
    )))
    .unwrap();
    let got = closed_reason(&mut ws);
    assert!(got.contains("too large") || got.contains("ended"), "{got}");
    let mut ws = good_client(&live);
    ws.send(Message::binary(vec![1u8, 2, 3])).unwrap();
    assert!(closed_reason(&mut ws).contains("binary"));
    // refused before the upgrade
    for (t, origin) in [
        ("0123", own_origin(&live)),
        ("", own_origin(&live)),
        (token.as_str(), "http://evil.example".to_string()),
    ] {
        match connect(&live, t, &origin) {
            Err(tungstenite::Error::Http(response)) => {
                assert_eq!(response.status(), 403, "token {t:?}, origin {origin}")
            }
            other => panic!("token {t:?}, origin {origin}: {:?}", other.map(|_| ())),
        }
    }
    assert!(http_status(&live, &format!("/?token={token}"), &host).contains("200"));
    // the page loads nothing from the network
    let page = http_response(&live, &format!("/?token={token}"), &host);
    assert!(page.contains("Content-Security-Policy: default-src 'none'"));
    let body = &page[page.find("\r\n\r\n").unwrap()..];
    for remote in ["http://", "https://", "src=\"", "<link", "@import"] {
        assert!(!body.contains(remote), "the page references {remote}");
    }
    assert!(http_status(&live, "/?token=nope", &host).contains("403"));
    assert!(http_status(&live, &format!("/../../etc/passwd?token={token}"), &host).contains("404"));
    assert!(http_status(&live, &format!("/?token={token}"), "evil.example").contains("421"));
    assert!(live.alive());
    // a value `--set` refuses is answered with its message; the page stays connected
    let mut ws = good_client(&live);
    ws.send(Message::text(
        r#"{"type":"set","key":"membrane.material.s0","value":-5}"#,
    ))
    .unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    let notice = loop {
        assert!(Instant::now() < deadline, "no notice for the refused value");
        if let Message::Text(t) = ws.read().unwrap() {
            let v: Value = serde_json::from_str(t.as_str()).unwrap();
            if v["type"] == "notice" {
                break v["message"].as_str().unwrap().to_string();
            }
        }
    };
    assert!(
        notice.contains("not applied") && notice.contains("s0"),
        "{notice}"
    );
    ws.send(Message::text(r#"{"type":"pause"}"#)).unwrap();
    drop(ws);
    let log = live.log();
    for reason in ["bad message", "foreign Origin", "wrong token"] {
        assert!(log.contains(reason), "the log has no `{reason}`:\n{log}");
    }
    assert!(!log.contains("panicked"), "{log}");
    // connections that say nothing hold every slot (8; more than that are opened, as a
    // closing page may still hold one for a moment): the next is refused, and once they time
    // out (5 s) a page is served again
    let idle: Vec<TcpStream> = (0..12)
        .map(|_| TcpStream::connect(live.host()).unwrap())
        .collect();
    std::thread::sleep(Duration::from_millis(300));
    let busy = http_status(&live, &format!("/?token={token}"), &host);
    assert!(
        busy.contains("503"),
        "a connection past the limit got {busy}"
    );
    std::thread::sleep(Duration::from_secs(6));
    drop(idle);
    assert!(http_status(&live, &format!("/?token={token}"), &host).contains("200"));
    live.stop();
    std::fs::remove_dir_all(&dir).ok();
}

/// The DevTools protocol over a WebSocket: commands by id, events skipped.
struct DevTools {
    ws: Socket,
    next: u64,
}

impl DevTools {
    fn call(&mut self, method: &str, params: Value) -> Value {
        self.next += 1;
        let id = self.next;
        let message = json!({"id": id, "method": method, "params": params}).to_string();
        self.ws.send(Message::text(message)).unwrap();
        loop {
            if let Message::Text(t) = self.ws.read().unwrap() {
                let v: Value = serde_json::from_str(t.as_str()).unwrap();
                if v["id"] == id {
                    assert!(v.get("error").is_none(), "{method}: {v}");
                    return v["result"].clone();
                }
            }
        }
    }

    fn eval(&mut self, expression: &str) -> Value {
        let r = self.call(
            "Runtime.evaluate",
            json!({"expression": expression, "returnByValue": true}),
        );
        r["result"]["value"].clone()
    }

    fn wait_for(&mut self, expression: &str, seconds: u64) -> Value {
        let deadline = Instant::now() + Duration::from_secs(seconds);
        loop {
            let v = self.eval(expression);
            if v.as_bool() != Some(false) && !v.is_null() {
                return v;
            }
            assert!(
                Instant::now() < deadline,
                "timed out waiting for {expression}"
            );
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    /// The screen point of the triangle centroid seen nearest to `(dx, dy)` px from the
    /// view's middle.
    fn point_on_cloth_near(&mut self, dx: f64, dy: f64) -> (f64, f64) {
        let at = self.eval(&format!(
            "(() => {{ let best = null, d = 1e9; const w = innerWidth / 2 + {dx}, h = innerHeight / 2 + {dy};
               for (let t = 0; ; t++) {{ const s = pericloth.screenOfTriangle(t);
                 if (!s) break;
                 const e = Math.hypot(s[0] - w, s[1] - h); if (e < d) {{ d = e; best = s; }} }}
               return best; }})()"
        ));
        (at[0].as_f64().unwrap(), at[1].as_f64().unwrap())
    }

    /// Presses the left button on the cloth nearest to `(dx, dy)` px from the middle (again,
    /// up to five times, where the moving cloth left the point before the press):
    /// the point pressed and the vertex the page grabbed.
    fn grab_near(&mut self, dx: f64, dy: f64) -> (f64, f64, i64) {
        for _ in 0..5 {
            let (x, y) = self.point_on_cloth_near(dx, dy);
            self.mouse("mousePressed", x, y);
            let grabbed = self.eval("pericloth.grabbed").as_i64().unwrap();
            if grabbed >= 0 {
                return (x, y, grabbed);
            }
            self.mouse("mouseReleased", x, y);
        }
        panic!("five presses near ({dx}, {dy}) px from the middle grabbed nothing");
    }

    fn mouse(&mut self, kind: &str, x: f64, y: f64) {
        // the left button is down while pressed and moved, up once released
        let buttons = (kind != "mouseReleased") as u32;
        self.call(
            "Input.dispatchMouseEvent",
            json!({"type": kind, "x": x, "y": y, "button": "left", "buttons": buttons, "clickCount": 1}),
        );
    }
}

/// A browser that is ended, with all its processes, when dropped (also when a test fails).
struct Browser(Child);

impl Drop for Browser {
    fn drop(&mut self) {
        kill_browser(&mut self.0);
    }
}

/// Opens `url` in headless Chromium with remote debugging; returns the browser and a DevTools
/// connection to the page.
fn open_in_chromium(url: &str, profile: &Path) -> (Browser, DevTools) {
    let child = Browser(
        chromium(profile)
            .arg("--remote-debugging-port=0")
            .arg(url)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(profile.with_extension("log")).unwrap())
            .spawn()
            .unwrap(),
    );
    let port_file = profile.join("DevToolsActivePort");
    let deadline = Instant::now() + Duration::from_secs(60);
    let port = loop {
        if let Some(p) = std::fs::read_to_string(&port_file)
            .ok()
            .and_then(|t| t.lines().next().map(str::to_string))
            .filter(|p| !p.is_empty())
        {
            break p;
        }
        assert!(
            Instant::now() < deadline,
            "chromium opened no DevTools port"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    let page = loop {
        let mut s = TcpStream::connect(format!("127.0.0.1:{port}")).unwrap();
        write!(
            s,
            "GET /json/list HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n\r\n"
        )
        .unwrap();
        let body = http_body(&mut s);
        let body = body.as_str();
        let list: Value = serde_json::from_str(body).unwrap_or(json!([]));
        let found = list.as_array().and_then(|l| {
            l.iter()
                .find(|t| {
                    t["type"] == "page"
                        && t["url"].as_str().is_some_and(|u| u.starts_with("http://"))
                })
                .and_then(|t| t["webSocketDebuggerUrl"].as_str().map(str::to_string))
        });
        if let Some(ws) = found {
            break ws;
        }
        assert!(Instant::now() < deadline, "no page in chromium: {body}");
        std::thread::sleep(Duration::from_millis(100));
    };
    let (ws, _) = tungstenite::connect(page).unwrap();
    (child, DevTools { ws, next: 0 })
}

/// The body of an HTTP response on `s`, by its Content-Length (DevTools keeps the
/// connection open).
fn http_body(s: &mut TcpStream) -> String {
    s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let mut reader = BufReader::new(s);
    let mut length = 0;
    loop {
        let mut line = String::new();
        reader.read_line(&mut line).unwrap();
        let line = line.trim();
        if line.is_empty() {
            break;
        }
        if let Some((k, v)) = line.split_once(':') {
            if k.eq_ignore_ascii_case("content-length") {
                length = v.trim().parse().unwrap();
            }
        }
    }
    let mut body = vec![0u8; length];
    reader.read_exact(&mut body).unwrap();
    String::from_utf8(body).unwrap()
}

fn frame_files(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("frame_"))
        })
        .collect();
    files.sort();
    files
}

/// The page in headless Chromium: it loads, frames arrive (the frame counter rises), the
/// screenshot shows the cloth, a drag pulls the grabbed vertex toward the cursor, pause stops
/// the counter; the session's frames have no intersection and replay bit for bit.
#[test]
fn the_page_shows_the_simulation_and_the_mouse_drags_the_cloth() {
    if !chromium_available() {
        return;
    }
    let dir = temp_dir("page");
    let out = dir.join("session");
    let live = Live::start(&dir, &["--out", out.to_str().unwrap()]);
    let (browser, mut page) = open_in_chromium(&live.url, &dir.join("profile"));
    page.call("Runtime.enable", json!({}));
    page.wait_for("window.pericloth && pericloth.frames > 2", 90);
    // frames keep arriving
    let a = page.eval("pericloth.sequence").as_u64().unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let b = page.eval("pericloth.sequence").as_u64().unwrap();
    assert!(b > a, "the frame counter stayed at {a}");
    assert!(page
        .eval("pericloth.status()")
        .as_str()
        .unwrap()
        .contains("vertices"));
    // the screenshot shows the cloth (front orange, back blue)
    let shot = page.call("Page.captureScreenshot", json!({"format": "png"}));
    let png = pericloth::export::base64::decode(shot["data"].as_str().unwrap()).unwrap();
    let img = Image::decode_png(&png).unwrap();
    let cloth = cloth_pixels(&img);
    let pixels = (img.width() * img.height()) as usize;
    assert!(
        cloth > pixels / 100,
        "only {cloth} cloth-coloured pixels of {pixels}"
    );
    // grab the free vertex nearest the middle of the view and drag 80 px up
    let (x, y, grabbed) = page.grab_near(0.0, 0.0);
    let before: Vec<f64> =
        serde_json::from_value(page.eval(&format!("pericloth.vertex({grabbed})"))).unwrap();
    for k in 1..=8 {
        page.mouse("mouseMoved", x, y - 10.0 * k as f64);
        std::thread::sleep(Duration::from_millis(30));
    }
    let target: Vec<f64> = serde_json::from_value(page.eval("pericloth.target")).unwrap();
    let distance = |p: &[f64]| {
        ((p[0] - target[0]).powi(2) + (p[1] - target[1]).powi(2) + (p[2] - target[2]).powi(2))
            .sqrt()
    };
    let initial = distance(&before);
    std::thread::sleep(Duration::from_millis(2500));
    let after: Vec<f64> =
        serde_json::from_value(page.eval(&format!("pericloth.vertex({grabbed})"))).unwrap();
    let left = distance(&after);
    println!("grabbed vertex {grabbed}: {initial:.4} m from the target at the grab, {left:.4} m after 2.5 s");
    assert!(initial > 0.01, "the drag moved the target only {initial} m");
    assert!(
        left < 0.5 * initial,
        "the vertex stayed {left:.4} m of {initial:.4} m from the target"
    );
    page.mouse("mouseReleased", x, y - 80.0);
    page.wait_for("pericloth.grabbed < 0", 10);
    // a second grab in a row, elsewhere, and a live setting
    page.eval("pericloth.send({type: 'set', key: 'membrane.bending', value: 0.02})");
    std::thread::sleep(Duration::from_millis(300));
    let (x2, y2, _) = page.grab_near(0.0, 60.0);
    for k in 1..=4 {
        page.mouse("mouseMoved", x2 + 10.0 * k as f64, y2);
        std::thread::sleep(Duration::from_millis(30));
    }
    std::thread::sleep(Duration::from_millis(1000));
    page.mouse("mouseReleased", x2 + 40.0, y2);
    // pause stops the counter
    page.eval("pericloth.send({type: 'pause'})");
    page.wait_for("!pericloth.playing", 30);
    std::thread::sleep(Duration::from_millis(500));
    let a = page.eval("pericloth.sequence").as_u64().unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let b = page.eval("pericloth.sequence").as_u64().unwrap();
    assert_eq!(a, b, "the counter moved while paused");
    drop(browser);
    let printed = live.stop();
    assert!(printed.contains("frames per second"), "{printed}");
    // no intersection in any frame, and the recording replays bit for bit
    let check = Command::new(env!("CARGO_BIN_EXE_pericloth"))
        .arg("check")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        check.status.success(),
        "{}",
        String::from_utf8_lossy(&check.stdout)
    );
    let replayed = dir.join("replayed");
    let replay = Command::new(env!("CARGO_BIN_EXE_pericloth"))
        .args(["run", "--replay"])
        .arg(&out)
        .arg("--out")
        .arg(&replayed)
        .args(["--threads", "1"])
        .output()
        .unwrap();
    assert!(
        replay.status.success(),
        "{}",
        String::from_utf8_lossy(&replay.stderr)
    );
    let (recorded, again) = (frame_files(&out), frame_files(&replayed));
    assert!(recorded.len() > 5, "{} frames recorded", recorded.len());
    assert_eq!(recorded.len(), again.len());
    for (a, b) in recorded.iter().zip(&again) {
        assert!(
            std::fs::read(a).unwrap() == std::fs::read(b).unwrap(),
            "{} differs",
            b.display()
        );
    }
    let log = std::fs::read_to_string(out.join("inputs.jsonl")).unwrap();
    for kind in [
        "\"grab\"",
        "\"drag\"",
        "\"release\"",
        "\"set\"",
        "\"pause\"",
        "\"end\"",
    ] {
        assert!(log.contains(kind), "no {kind} in inputs.jsonl");
    }
    assert_eq!(log.matches("\"grab\"").count(), 2, "{log}");
    std::fs::remove_dir_all(&dir).ok();
}
