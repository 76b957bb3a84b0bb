//! The one HTTP exchange of a connection: the request line and headers (parsed by `httparse`,
//! at most [`MAX_REQUEST_BYTES`]), checked before anything is served.
//!
//! Any web page the user visits can make the browser open a connection to loopback, so a
//! request is served only when its `Host` is the server's own address (no DNS rebinding), its
//! query carries the session's token, and — for the WebSocket — its `Origin` is the page's own
//! origin. Only two paths exist: `/` (the page) and `/ws` (the socket).

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::Duration;

/// The most bytes of request line and headers read.
pub const MAX_REQUEST_BYTES: usize = 8192;

/// A checked request.
#[derive(Debug, PartialEq)]
pub enum Request {
    /// `GET /?token=…`: the page.
    Page,
    /// `GET /ws?token=…` with a WebSocket upgrade: the `Sec-WebSocket-Key` and the bytes read
    /// past the headers.
    Socket {
        /// The client's key.
        key: String,
        /// Bytes after the request (the socket's first frames, if the client sent any).
        rest: Vec<u8>,
    },
}

/// A refused request: the status line to answer with and the reason to log.
#[derive(Debug, PartialEq)]
pub struct Refusal {
    /// E.g. `403 Forbidden`.
    pub status: &'static str,
    /// What was wrong.
    pub reason: String,
}

fn refuse(status: &'static str, reason: impl Into<String>) -> Refusal {
    Refusal {
        status,
        reason: reason.into(),
    }
}

/// What a request is checked against.
#[derive(Clone, Debug)]
pub struct Expect {
    /// The `Host` values accepted (`127.0.0.1:PORT`, `localhost:PORT`, …).
    pub hosts: Vec<String>,
    /// The session token.
    pub token: String,
}

/// Reads the request from `stream` (5 s at most) and checks it.
pub fn read_request(stream: &mut TcpStream, expect: &Expect) -> Result<Request, Refusal> {
    stream
        .set_read_timeout(Some(Duration::from_secs(5)))
        .map_err(|e| refuse("500 Internal Server Error", e.to_string()))?;
    let mut buffer = Vec::with_capacity(1024);
    let mut chunk = [0u8; 1024];
    loop {
        let n = stream
            .read(&mut chunk)
            .map_err(|e| refuse("408 Request Timeout", format!("reading the request: {e}")))?;
        if n == 0 {
            return Err(refuse("400 Bad Request", "connection closed mid-request"));
        }
        buffer.extend_from_slice(&chunk[..n]);
        let mut headers = [httparse::EMPTY_HEADER; 32];
        let mut request = httparse::Request::new(&mut headers);
        match request.parse(&buffer) {
            Ok(httparse::Status::Complete(length)) => {
                return check(&request, expect, buffer[length..].to_vec());
            }
            Ok(httparse::Status::Partial) if buffer.len() < MAX_REQUEST_BYTES => continue,
            Ok(httparse::Status::Partial) => {
                return Err(refuse(
                    "431 Request Header Fields Too Large",
                    format!("request headers over {MAX_REQUEST_BYTES} bytes"),
                ))
            }
            Err(e) => return Err(refuse("400 Bad Request", format!("malformed request: {e}"))),
        }
    }
}

/// The checks of the module docs on a parsed request.
pub fn check(
    request: &httparse::Request,
    expect: &Expect,
    rest: Vec<u8>,
) -> Result<Request, Refusal> {
    let header = |name: &str| -> Option<&str> {
        request
            .headers
            .iter()
            .find(|h| h.name.eq_ignore_ascii_case(name))
            .and_then(|h| std::str::from_utf8(h.value).ok())
            .map(str::trim)
    };
    if request.method != Some("GET") {
        return Err(refuse("405 Method Not Allowed", "only GET is served"));
    }
    let host = header("host").ok_or_else(|| refuse("400 Bad Request", "no Host header"))?;
    if !expect.hosts.iter().any(|h| h.eq_ignore_ascii_case(host)) {
        return Err(refuse(
            "421 Misdirected Request",
            format!("Host `{host}` is not this server"),
        ));
    }
    let target = request.path.unwrap_or("");
    let (path, query) = target.split_once('?').unwrap_or((target, ""));
    let token = query
        .split('&')
        .find_map(|kv| kv.strip_prefix("token="))
        .unwrap_or("");
    if !same_secret(token.as_bytes(), expect.token.as_bytes()) {
        return Err(refuse("403 Forbidden", "missing or wrong token"));
    }
    match path {
        "/" => Ok(Request::Page),
        "/ws" => {
            let origin =
                header("origin").ok_or_else(|| refuse("403 Forbidden", "no Origin header"))?;
            if !origin.eq_ignore_ascii_case(&format!("http://{host}")) {
                return Err(refuse(
                    "403 Forbidden",
                    format!("foreign Origin `{origin}`"),
                ));
            }
            let upgrade = header("upgrade").unwrap_or("");
            let version = header("sec-websocket-version").unwrap_or("");
            let key = header("sec-websocket-key").unwrap_or("");
            if !upgrade.eq_ignore_ascii_case("websocket") || version != "13" || key.is_empty() {
                return Err(refuse(
                    "426 Upgrade Required",
                    "not a WebSocket (version 13) upgrade",
                ));
            }
            Ok(Request::Socket {
                key: key.to_string(),
                rest,
            })
        }
        other => Err(refuse("404 Not Found", format!("no such path `{other}`"))),
    }
}

/// Compares two secrets in time that depends only on their lengths.
fn same_secret(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |d, (x, y)| d | (x ^ y)) == 0
}

/// Answers `refusal` and closes.
pub fn answer_refusal(stream: &mut TcpStream, refusal: &Refusal) {
    let body = format!("{}\n", refusal.status);
    let _ = write!(
        stream,
        "HTTP/1.1 {}\r\nContent-Type: text/plain; charset=utf-8\r\nContent-Length: {}\r\n\
         Connection: close\r\n\r\n{body}",
        refusal.status,
        body.len()
    );
    let _ = stream.flush();
    let _ = stream.shutdown(std::net::Shutdown::Write);
}

/// Serves the page: no caching, no referrer (the address carries the token), and a content
/// security policy that lets it load nothing and connect only to its own socket.
pub fn answer_page(stream: &mut TcpStream, page: &str) -> std::io::Result<()> {
    write!(
        stream,
        "HTTP/1.1 200 OK\r\nContent-Type: text/html; charset=utf-8\r\nContent-Length: {}\r\n\
         Cache-Control: no-store\r\nReferrer-Policy: no-referrer\r\n\
         X-Content-Type-Options: nosniff\r\nX-Frame-Options: DENY\r\n\
         Content-Security-Policy: default-src 'none'; script-src 'unsafe-inline'; \
         style-src 'unsafe-inline'; img-src data:; connect-src 'self'\r\n\
         Connection: close\r\n\r\n",
        page.len()
    )?;
    stream.write_all(page.as_bytes())?;
    stream.flush()
}

/// Accepts the WebSocket upgrade for `key`.
pub fn answer_upgrade(stream: &mut TcpStream, key: &str) -> std::io::Result<()> {
    let accept = tungstenite::handshake::derive_accept_key(key.as_bytes());
    write!(
        stream,
        "HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Accept: {accept}\r\n\r\n"
    )?;
    stream.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Request, Refusal> {
        let expect = Expect {
            hosts: vec!["127.0.0.1:8000".into(), "localhost:8000".into()],
            token: "abc123".into(),
        };
        let mut headers = [httparse::EMPTY_HEADER; 32];
        let mut request = httparse::Request::new(&mut headers);
        let n = match request.parse(text.as_bytes()).unwrap() {
            httparse::Status::Complete(n) => n,
            httparse::Status::Partial => panic!("partial"),
        };
        check(&request, &expect, text.as_bytes()[n..].to_vec())
    }

    const SOCKET: &str = "Upgrade: websocket\r\nConnection: Upgrade\r\n\
        Sec-WebSocket-Version: 13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n";

    #[test]
    fn the_page_and_the_socket_are_served_with_the_token_host_and_origin() {
        assert_eq!(
            parse("GET /?token=abc123 HTTP/1.1\r\nHost: 127.0.0.1:8000\r\n\r\n"),
            Ok(Request::Page)
        );
        let ws = parse(&format!(
            "GET /ws?token=abc123 HTTP/1.1\r\nHost: localhost:8000\r\n\
             Origin: http://localhost:8000\r\n{SOCKET}\r\n"
        ));
        assert!(matches!(ws, Ok(Request::Socket { .. })), "{ws:?}");
    }

    #[test]
    fn foreign_requests_are_refused() {
        let cases = [
            (
                "GET /?token=abc124 HTTP/1.1\r\nHost: 127.0.0.1:8000\r\n\r\n",
                "403",
            ),
            ("GET / HTTP/1.1\r\nHost: 127.0.0.1:8000\r\n\r\n", "403"),
            (
                "GET /?token=abc123 HTTP/1.1\r\nHost: evil.example:8000\r\n\r\n",
                "421",
            ),
            ("GET /?token=abc123 HTTP/1.1\r\n\r\n", "400"),
            (
                "POST /?token=abc123 HTTP/1.1\r\nHost: 127.0.0.1:8000\r\n\r\n",
                "405",
            ),
            (
                "GET /etc/passwd?token=abc123 HTTP/1.1\r\nHost: 127.0.0.1:8000\r\n\r\n",
                "404",
            ),
        ];
        for (text, status) in cases {
            let e = parse(text).unwrap_err();
            assert!(e.status.starts_with(status), "{text}: {e:?}");
        }
        let foreign = format!(
            "GET /ws?token=abc123 HTTP/1.1\r\nHost: 127.0.0.1:8000\r\n\
             Origin: http://evil.example\r\n{SOCKET}\r\n"
        );
        let e = parse(&foreign).unwrap_err();
        assert!(e.reason.contains("foreign Origin"), "{e:?}");
        let no_origin =
            format!("GET /ws?token=abc123 HTTP/1.1\r\nHost: 127.0.0.1:8000\r\n{SOCKET}\r\n");
        assert!(parse(&no_origin).unwrap_err().reason.contains("no Origin"));
        let no_upgrade = "GET /ws?token=abc123 HTTP/1.1\r\nHost: 127.0.0.1:8000\r\n\
                          Origin: http://127.0.0.1:8000\r\n\r\n";
        assert!(parse(no_upgrade).unwrap_err().status.starts_with("426"));
    }
}
