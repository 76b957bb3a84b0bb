//! Drives a running `pericloth live` session as a page would, without a browser: grabs the
//! free vertex nearest the membranes' centre and drags it around a 5 cm circle for a while,
//! then lets go. The session's own summary (printed by `pericloth live` at Ctrl-C) then has the
//! frames per second and the delays from each drag message to the frame that includes it.
//! `cargo run --release --example live_drag -- 'http://127.0.0.1:PORT/?token=…' [seconds]`
use serde_json::{json, Value};
use std::time::{Duration, Instant};
use tungstenite::client::IntoClientRequest;
use tungstenite::Message;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let url = args.first().expect("the address `pericloth live` printed");
    let seconds: f64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(10.0);
    let host = url["http://".len()..]
        .split('/')
        .next()
        .unwrap()
        .to_string();
    let token = url.split("token=").nth(1).expect("a token in the address");
    let mut request = format!("ws://{host}/ws?token={token}")
        .into_client_request()
        .unwrap();
    let origin = format!("http://{host}").parse().unwrap();
    request.headers_mut().insert("Origin", origin);
    let (mut ws, _) = tungstenite::connect(request).expect("connect");
    let hello: Value = match ws.read().unwrap() {
        Message::Text(t) => serde_json::from_str(t.as_str()).unwrap(),
        other => panic!("no hello: {other:?}"),
    };
    let n = hello["scene"]["vertexCount"].as_u64().unwrap() as usize;
    let pinned = pericloth::export::base64::decode(hello["pinned"].as_str().unwrap()).unwrap();
    // the newest frame's positions
    let positions = loop {
        if let Message::Binary(b) = ws.read().unwrap() {
            let p: Vec<[f64; 3]> = (0..n)
                .map(|i| {
                    let at = |k: usize| {
                        let o = 48 + 12 * i + 4 * k;
                        f32::from_le_bytes(b[o..o + 4].try_into().unwrap()) as f64
                    };
                    [at(0), at(1), at(2)]
                })
                .collect();
            break p;
        }
    };
    let center = positions.iter().fold([0.0; 3], |c, p| {
        [
            c[0] + p[0] / n as f64,
            c[1] + p[1] / n as f64,
            c[2] + p[2] / n as f64,
        ]
    });
    let d = |p: &[f64; 3]| (0..3).map(|k| (p[k] - center[k]).powi(2)).sum::<f64>();
    let vertex = (0..n)
        .filter(|&i| pinned[i] == 0)
        .min_by(|&a, &b| d(&positions[a]).total_cmp(&d(&positions[b])))
        .expect("a free vertex");
    let p = positions[vertex];
    ws.send(Message::text(
        json!({"type": "grab", "vertex": vertex, "target": p}).to_string(),
    ))
    .unwrap();
    let start = Instant::now();
    let mut sent = 0;
    while start.elapsed().as_secs_f64() < seconds {
        let a = start.elapsed().as_secs_f64() * 2.0;
        let target = [
            p[0] + 0.05 * a.cos() - 0.05,
            p[1] + 0.05,
            p[2] + 0.05 * a.sin(),
        ];
        ws.send(Message::text(
            json!({"type": "drag", "target": target}).to_string(),
        ))
        .unwrap();
        sent += 1;
        // read what arrived meanwhile (frames), so the socket does not back up
        let until = Instant::now() + Duration::from_millis(50);
        while Instant::now() < until {
            let _ = ws.read();
        }
    }
    ws.send(Message::text(r#"{"type":"release"}"#)).unwrap();
    println!("grabbed vertex {vertex}, sent {sent} drag messages over {seconds} s");
}
