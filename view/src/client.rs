//! A plain Foxglove WebSocket client, for benchmarks and checks from Rust: it connects (the
//! `foxglove.sdk.v1` subprotocol), subscribes to every channel the server advertises, and reads
//! and counts every message until told to stop or the server closes. (The tests read the viewer
//! with Foxglove's own JavaScript client instead: tests/node/view_client.mjs.)

use std::collections::BTreeMap;
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use tungstenite::client::IntoClientRequest;
use tungstenite::http::HeaderValue;
use tungstenite::Message;

/// The subprotocol of the Foxglove SDK's server.
pub const SUBPROTOCOL: &str = "foxglove.sdk.v1";

/// The client failed.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The TCP connection failed.
    #[error("connecting to {addr}: {source}")]
    Connect {
        /// The server.
        addr: SocketAddr,
        /// The OS error.
        source: std::io::Error,
    },
    /// The WebSocket handshake or a read failed.
    #[error("WebSocket: {0}")]
    WebSocket(#[from] Box<tungstenite::Error>),
}

impl From<tungstenite::Error> for ClientError {
    fn from(e: tungstenite::Error) -> Self {
        ClientError::WebSocket(Box::new(e))
    }
}

/// What a client received, per topic.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Received {
    /// Messages per topic.
    pub messages: BTreeMap<String, u64>,
}

/// Connects to `addr`, subscribes to every channel, and reads until `stop` (looked at every
/// 100 ms) or the server closes.
pub fn watch(addr: SocketAddr, stop: &AtomicBool) -> Result<Received, ClientError> {
    let stream =
        TcpStream::connect(addr).map_err(|source| ClientError::Connect { addr, source })?;
    stream
        .set_read_timeout(Some(Duration::from_millis(100)))
        .map_err(|source| ClientError::Connect { addr, source })?;
    let mut request = format!("ws://{addr}").into_client_request()?;
    request.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        HeaderValue::from_static(SUBPROTOCOL),
    );
    let (mut ws, _) = tungstenite::client(request, stream).map_err(|e| match e {
        tungstenite::HandshakeError::Failure(e) => ClientError::from(e),
        tungstenite::HandshakeError::Interrupted(_) => {
            ClientError::from(tungstenite::Error::ConnectionClosed)
        }
    })?;
    let mut topics: BTreeMap<u64, String> = BTreeMap::new();
    let mut by_subscription: BTreeMap<u32, String> = BTreeMap::new();
    let mut received = Received::default();
    while !stop.load(Ordering::Relaxed) {
        let msg = match ws.read() {
            Ok(m) => m,
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                continue
            }
            Err(tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed) => break,
            Err(e) => return Err(e.into()),
        };
        match msg {
            Message::Text(text) => {
                let Ok(json) = serde_json::from_str::<serde_json::Value>(&text) else {
                    continue;
                };
                if json["op"] != "advertise" {
                    continue;
                }
                let mut subscriptions = Vec::new();
                for ch in json["channels"].as_array().into_iter().flatten() {
                    let (Some(id), Some(topic)) = (ch["id"].as_u64(), ch["topic"].as_str()) else {
                        continue;
                    };
                    let sub = u32::try_from(topics.len() + 1).unwrap_or(u32::MAX);
                    topics.insert(id, topic.to_owned());
                    by_subscription.insert(sub, topic.to_owned());
                    subscriptions.push(serde_json::json!({"id": sub, "channelId": id}));
                }
                let subscribe =
                    serde_json::json!({"op": "subscribe", "subscriptions": subscriptions});
                ws.send(Message::text(subscribe.to_string()))?;
            }
            // Message data: opcode 1, subscription id, log time, the message.
            Message::Binary(data) if data.len() >= 13 && data[0] == 1 => {
                let sub = u32::from_le_bytes([data[1], data[2], data[3], data[4]]);
                if let Some(topic) = by_subscription.get(&sub) {
                    *received.messages.entry(topic.clone()).or_default() += 1;
                }
            }
            Message::Close(_) => break,
            _ => {}
        }
    }
    let _ = ws.close(None);
    Ok(received)
}
