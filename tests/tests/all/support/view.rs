//! Shared by the `view_*` tests: `vservo view` as a child process (its printed address read from
//! its stdout), and a minimal client of the Foxglove WebSocket protocol (`tungstenite`, offering
//! the subprotocol `foxglove.sdk.v1`): the advertised channels, subscribing, message frames.

#![allow(dead_code)]

use super::daemon::Proc;
use ipc_schema::Prefix;
use serde_json::{json, Value};
use std::io::{BufRead, BufReader};
use std::net::TcpStream;
use std::path::Path;
use std::sync::mpsc;
use std::time::{Duration, Instant};
use tungstenite::client::IntoClientRequest;
use tungstenite::{HandshakeError, Message, WebSocket};

/// The subprotocol the client offers.
pub const SUBPROTOCOL: &str = "foxglove.sdk.v1";

/// `vservo view --prefix P --port 0 EXTRA...`, and the port it printed (waits up to `timeout`
/// for the line `vservo view: listening on ws://127.0.0.1:PORT`).
pub fn start_view(prefix: &Prefix, extra: &[&str], dir: &Path, timeout: Duration) -> (Proc, u16) {
    let mut args: Vec<String> = ["view", "--prefix", prefix.as_str(), "--port", "0"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    args.extend(extra.iter().map(|s| s.to_string()));
    let mut p = Proc::spawn_piped("vservo", &args, dir);
    let out = p.child.stdout.take().expect("piped stdout");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let start = Instant::now();
    let line = loop {
        let left = timeout.saturating_sub(start.elapsed());
        match rx.recv_timeout(left.max(Duration::from_millis(1))) {
            Ok(l) if l.starts_with("vservo view: listening on ") => break l,
            Ok(_) => {}
            Err(_) => panic!(
                "vservo view printed no address in {timeout:?}; stderr:\n{}",
                p.log_text()
            ),
        }
    };
    let want = "vservo view: listening on ws://127.0.0.1:";
    let port = line
        .strip_prefix(want)
        .and_then(|p| p.parse::<u16>().ok())
        .unwrap_or_else(|| panic!("not `{want}PORT`: {line:?}"));
    assert_ne!(port, 0, "the printed port is the bound one");
    (p, port)
}

/// A Foxglove WebSocket client.
pub struct Client {
    pub ws: WebSocket<TcpStream>,
    /// The subprotocol the server chose.
    pub protocol: String,
}

/// An advertised channel.
#[derive(Debug, Clone)]
pub struct Channel {
    pub id: u64,
    pub topic: String,
    pub encoding: String,
    pub schema_name: String,
    pub schema_encoding: String,
    pub schema: String,
}

/// A message frame (binary opcode 1).
#[derive(Debug, Clone)]
pub struct Frame {
    pub subscription: u32,
    pub log_time_ns: u64,
    pub payload: Vec<u8>,
}

impl Client {
    /// Connects to `ws://127.0.0.1:port`, offering [`SUBPROTOCOL`].
    pub fn connect(port: u16) -> Client {
        Client::connect_offering(port, SUBPROTOCOL).expect("WebSocket handshake")
    }

    /// Connects to `ws://127.0.0.1:port`, offering the subprotocol `protocol`; the handshake's
    /// error (an HTTP response the server refused with) otherwise.
    pub fn connect_offering(port: u16, protocol: &str) -> Result<Client, tungstenite::Error> {
        let stream = TcpStream::connect(("127.0.0.1", port)).expect("connect to vservo view");
        // reads wait at most this long, so every wait below is a bounded poll
        stream
            .set_read_timeout(Some(Duration::from_millis(200)))
            .unwrap();
        let mut req = format!("ws://127.0.0.1:{port}")
            .into_client_request()
            .unwrap();
        req.headers_mut()
            .insert("Sec-WebSocket-Protocol", protocol.parse().unwrap());
        let deadline = Instant::now() + Duration::from_secs(60);
        let mut r = tungstenite::client(req, stream);
        let (ws, resp) = loop {
            match r {
                Ok(x) => break x,
                // a read timed out in the middle of the handshake: go on with it
                Err(HandshakeError::Interrupted(mid)) => {
                    assert!(Instant::now() < deadline, "no handshake in 60 s");
                    r = mid.handshake();
                }
                Err(HandshakeError::Failure(e)) => return Err(e),
            }
        };
        let protocol = resp
            .headers()
            .get("Sec-WebSocket-Protocol")
            .and_then(|v| v.to_str().ok())
            .unwrap_or_default()
            .to_string();
        Ok(Client { ws, protocol })
    }

    /// The next message, or `None` when none came before `deadline`.
    pub fn next(&mut self, deadline: Instant) -> Option<Message> {
        while Instant::now() < deadline {
            match self.ws.read() {
                Ok(m) => return Some(m),
                Err(tungstenite::Error::Io(e))
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) => {}
                Err(e) => panic!("WebSocket read: {e}"),
            }
        }
        None
    }

    /// The channels advertised until every topic of `topics` is (panics after `timeout`).
    pub fn channels(&mut self, topics: &[&str], timeout: Duration) -> Vec<Channel> {
        let deadline = Instant::now() + timeout;
        let mut got: Vec<Channel> = Vec::new();
        while !topics.iter().all(|t| got.iter().any(|c| c.topic == *t)) {
            let Some(m) = self.next(deadline) else {
                panic!("no advertisement of all of {topics:?} in {timeout:?}; got {got:?}")
            };
            let Message::Text(t) = m else { continue };
            let v: Value = serde_json::from_str(t.as_str()).expect("a JSON text message");
            if v["op"] != "advertise" {
                continue;
            }
            for c in v["channels"].as_array().expect("channels") {
                let s = |k: &str| c[k].as_str().unwrap_or_default().to_string();
                got.push(Channel {
                    id: c["id"].as_u64().expect("channel id"),
                    topic: s("topic"),
                    encoding: s("encoding"),
                    schema_name: s("schemaName"),
                    schema_encoding: s("schemaEncoding"),
                    schema: s("schema"),
                });
            }
        }
        got
    }

    /// Subscribes to `(subscription id, channel id)`s.
    pub fn subscribe(&mut self, subs: &[(u32, u64)]) {
        let subs: Vec<Value> = subs
            .iter()
            .map(|(id, ch)| json!({"id": id, "channelId": ch}))
            .collect();
        let m = json!({"op": "subscribe", "subscriptions": subs});
        self.ws
            .send(Message::Text(m.to_string().into()))
            .expect("send subscribe");
    }

    /// The next message frame, or `None` when none came before `deadline`.
    pub fn frame(&mut self, deadline: Instant) -> Option<Frame> {
        loop {
            let Message::Binary(b) = self.next(deadline)? else {
                continue;
            };
            if b.first() != Some(&1) {
                continue;
            }
            assert!(b.len() >= 13, "a message frame of {} bytes", b.len());
            return Some(Frame {
                subscription: u32::from_le_bytes(b[1..5].try_into().unwrap()),
                log_time_ns: u64::from_le_bytes(b[5..13].try_into().unwrap()),
                payload: b[13..].to_vec(),
            });
        }
    }
}
