//! The server over real sockets: the page and its assets are served, a WebSocket session
//! answers valid, invalid and out-of-range messages (and survives them), foreign origins and
//! hosts are refused, and the session limit holds.

use futures_util::{SinkExt, StreamExt};
use metarl_web::{ServeOptions, serve};
use serde_json::Value;
use std::net::SocketAddr;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

type Ws = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<TcpStream>>;

async fn start(max_sessions: usize) -> SocketAddr {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let opts = ServeOptions {
        host: addr.ip(),
        port: addr.port(),
        max_sessions,
    };
    tokio::spawn(serve(listener, opts));
    addr
}

async fn http_get(addr: SocketAddr, path: &str, host: &str) -> String {
    let mut tcp = TcpStream::connect(addr).await.unwrap();
    let req = format!("GET {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n");
    tcp.write_all(req.as_bytes()).await.unwrap();
    let mut out = String::new();
    tcp.read_to_string(&mut out).await.unwrap();
    out
}

async fn connect(addr: SocketAddr) -> Ws {
    tokio_tungstenite::connect_async(format!("ws://{addr}/ws"))
        .await
        .unwrap()
        .0
}

/// The next JSON message of type `kind`, skipping others (snapshots arrive unprompted).
async fn next_of(ws: &mut Ws, kind: &str) -> Value {
    loop {
        let msg = tokio::time::timeout(Duration::from_secs(10), ws.next())
            .await
            .unwrap_or_else(|_| panic!("no `{kind}` message within 10 s"))
            .expect("socket open")
            .unwrap();
        if let Message::Text(t) = msg {
            let v: Value = serde_json::from_str(t.as_str()).unwrap();
            if v["type"] == kind {
                return v;
            }
        }
    }
}

async fn send(ws: &mut Ws, text: &str) {
    ws.send(Message::Text(text.into())).await.unwrap();
}

#[tokio::test]
async fn serves_the_embedded_page() {
    let addr = start(2).await;
    let page = http_get(addr, "/", &addr.to_string()).await;
    assert!(page.starts_with("HTTP/1.1 200"), "{page}");
    assert!(page.contains("content-security-policy: default-src 'none'"));
    assert!(page.contains("<svg id=\"grid\""));
    assert!(
        !page.contains("https://"),
        "no CDN or other external resource"
    );
    let js = http_get(addr, "/app.js", &addr.to_string()).await;
    assert!(js.contains("text/javascript") && js.contains("new WebSocket"));
    let css = http_get(addr, "/app.css", &addr.to_string()).await;
    assert!(css.contains("text/css") && css.contains("@media"));
    assert!(
        http_get(addr, "/nope", &addr.to_string())
            .await
            .starts_with("HTTP/1.1 404")
    );
    // Bound to loopback: a foreign Host header (DNS rebinding) is refused.
    let evil = http_get(addr, "/", &format!("evil.example:{}", addr.port())).await;
    assert!(evil.starts_with("HTTP/1.1 403"), "{evil}");
    let local = http_get(addr, "/", &format!("localhost:{}", addr.port())).await;
    assert!(local.starts_with("HTTP/1.1 200"));
}

#[tokio::test]
async fn a_session_answers_valid_invalid_and_out_of_range_messages() {
    let addr = start(2).await;
    let mut ws = connect(addr).await;
    let hello = next_of(&mut ws, "hello").await;
    assert_eq!(hello["scenarios"].as_array().unwrap().len(), 6);
    let world = next_of(&mut ws, "world").await;
    assert_eq!(world["name"], "classic");
    assert_eq!(
        next_of(&mut ws, "snapshot").await["steps"],
        0,
        "the greeting ends with a snapshot"
    );

    // Valid: a step moves the agent one step.
    send(&mut ws, r#"{"type":"step"}"#).await;
    let snap = next_of(&mut ws, "snapshot").await;
    assert_eq!(snap["steps"], 1);

    // Malformed: an error, then the settings (unchanged), and the session lives on.
    send(&mut ws, "{this is not json").await;
    let err = next_of(&mut ws, "error").await;
    assert!(
        err["message"]
            .as_str()
            .unwrap()
            .contains("malformed message"),
        "{err}"
    );
    assert_eq!(next_of(&mut ws, "settings").await["gamma"], 0.95);

    // Out of range.
    send(&mut ws, r#"{"type":"set","gamma":1.5}"#).await;
    let err = next_of(&mut ws, "error").await;
    assert!(
        err["message"]
            .as_str()
            .unwrap()
            .contains("0 <= gamma <= 0.99"),
        "{err}"
    );

    // Binary frames are not part of the protocol.
    ws.send(Message::Binary(vec![1, 2, 3].into()))
        .await
        .unwrap();
    let err = next_of(&mut ws, "error").await;
    assert!(err["message"].as_str().unwrap().contains("binary"), "{err}");

    // Still alive and still obeying: switch to Cliff Walk, set gamma 0.5, play.
    send(&mut ws, r#"{"type":"scenario","name":"cliff"}"#).await;
    assert_eq!(next_of(&mut ws, "world").await["name"], "cliff");
    assert_eq!(
        next_of(&mut ws, "settings").await["gamma"],
        0.95,
        "cliff's own gamma"
    );
    send(
        &mut ws,
        r#"{"type":"set","gamma":0.5,"speed":{"unit":"max"}}"#,
    )
    .await;
    assert_eq!(next_of(&mut ws, "settings").await["gamma"], 0.5);
    send(&mut ws, r#"{"type":"play"}"#).await;
    // Snapshots stream by themselves while playing.
    let mut episodes = 0;
    for _ in 0..5 {
        episodes = next_of(&mut ws, "snapshot").await["episode"]
            .as_u64()
            .unwrap();
    }
    assert!(episodes > 0, "learning went on without prompting");
}

#[tokio::test]
async fn a_message_flood_is_cut_off_with_one_error() {
    let addr = start(2).await;
    let mut ws = connect(addr).await;
    next_of(&mut ws, "hello").await;
    for _ in 0..80 {
        send(&mut ws, r#"{"type":"pause"}"#).await;
    }
    let err = next_of(&mut ws, "error").await;
    assert!(
        err["message"]
            .as_str()
            .unwrap()
            .contains("too many messages"),
        "{err}"
    );
}

#[tokio::test]
async fn foreign_origins_are_refused() {
    let addr = start(2).await;
    let mut req = format!("ws://{addr}/ws").into_client_request().unwrap();
    req.headers_mut()
        .insert("Origin", "http://evil.example".parse().unwrap());
    let err = tokio_tungstenite::connect_async(req)
        .await
        .unwrap_err()
        .to_string();
    assert!(err.contains("403"), "{err}");
    let mut req = format!("ws://{addr}/ws").into_client_request().unwrap();
    req.headers_mut()
        .insert("Origin", format!("http://{addr}").parse().unwrap());
    assert!(
        tokio_tungstenite::connect_async(req).await.is_ok(),
        "its own origin is fine"
    );
}

#[tokio::test]
async fn the_session_limit_holds_and_frees_slots() {
    let addr = start(1).await;
    let mut first = connect(addr).await;
    next_of(&mut first, "hello").await;
    let mut second = connect(addr).await;
    let err = next_of(&mut second, "error").await;
    assert!(err["message"].as_str().unwrap().contains("busy"), "{err}");
    // Closing the first tab frees its slot.
    first.close(None).await.unwrap();
    drop(first);
    let mut third = None;
    for _ in 0..50 {
        let mut ws = connect(addr).await;
        let v = tokio::time::timeout(Duration::from_secs(5), ws.next())
            .await
            .unwrap()
            .unwrap()
            .unwrap();
        if let Message::Text(t) = v
            && t.as_str().contains("\"hello\"")
        {
            third = Some(ws);
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(
        third.is_some(),
        "a slot came free after the first session closed"
    );
}

/// The close frame the server ends the socket with (skipping the messages before it).
async fn close_frame(ws: &mut Ws) -> (u16, String) {
    loop {
        let msg = tokio::time::timeout(Duration::from_secs(10), ws.next())
            .await
            .expect("the server closes within 10 s");
        match msg {
            Some(Ok(Message::Close(Some(f)))) => return (f.code.into(), f.reason.to_string()),
            Some(Ok(Message::Close(None))) | None => panic!("closed without a code"),
            Some(Ok(_)) => continue,
            Some(Err(e)) => panic!("the connection was dropped without a close frame: {e}"),
        }
    }
}

#[tokio::test]
async fn frames_the_transport_refuses_get_their_close_code_and_reason() {
    use tokio_tungstenite::tungstenite::protocol::frame::Frame;
    use tokio_tungstenite::tungstenite::protocol::frame::coding::{Data, OpCode};
    let addr = start(2).await;
    // Over the transport's size limit (16 x the protocol's 4096 bytes): 1009, "too big".
    let mut ws = connect(addr).await;
    next_of(&mut ws, "hello").await;
    send(&mut ws, &"x".repeat(100_000)).await;
    let (code, reason) = close_frame(&mut ws).await;
    assert_eq!(code, 1009, "{reason}");
    assert!(
        reason.contains("too big") && reason.contains("65536"),
        "{reason}"
    );
    // A text frame that is not UTF-8: 1007.
    let mut ws = connect(addr).await;
    next_of(&mut ws, "hello").await;
    let frame = Frame::message(vec![b'{', 0xff, 0xfe, b'}'], OpCode::Data(Data::Text), true);
    ws.send(Message::Frame(frame)).await.unwrap();
    let (code, reason) = close_frame(&mut ws).await;
    assert_eq!(code, 1007, "{reason}");
    assert!(reason.contains("UTF-8"), "{reason}");
    // The server is still there for the next tab.
    let mut ws = connect(addr).await;
    next_of(&mut ws, "hello").await;
}
