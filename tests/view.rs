//! `anticipate view` against a real pipeline: the Foxglove WebSocket
//! protocol as a client sees it, several clients, one that never reads, and
//! the page in a real browser.

use anticipate_tests::*;
use futures_util::{SinkExt, StreamExt};
use std::process::Command;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::{Message, client::IntoClientRequest, http::HeaderValue};

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .unwrap_or_else(|e| panic!("{e}"))
}

/// `anticipate view` on `ns` at `port`, up when this returns.
fn view(ns: &str, port: u16, extra: &[&str]) -> Proc {
    let mut cmd = Command::new(bin("anticipate"));
    cmd.args(["view", "--namespace", ns, "--port", &port.to_string()])
        .args(extra);
    let p = Proc::spawn("anticipate view", cmd);
    let t0 = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            t0.elapsed() < Duration::from_secs(15),
            "view never listened"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    p
}

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn connect(port: u16) -> Ws {
    let mut req = format!("ws://127.0.0.1:{port}/")
        .into_client_request()
        .unwrap_or_else(|e| panic!("{e}"));
    req.headers_mut().insert(
        "sec-websocket-protocol",
        HeaderValue::from_static("foxglove.websocket.v1"),
    );
    let (ws, resp) = tokio_tungstenite::connect_async(req)
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        resp.headers()
            .get("sec-websocket-protocol")
            .and_then(|v| v.to_str().ok()),
        Some("foxglove.websocket.v1")
    );
    ws
}

async fn text(ws: &mut Ws) -> serde_json::Value {
    loop {
        match ws.next().await {
            Some(Ok(Message::Text(t))) => return serde_json::from_str(&t).unwrap_or_default(),
            Some(Ok(_)) => continue,
            other => panic!("no text message: {other:?}"),
        }
    }
}

/// A frame: (subscription id, log time, payload JSON).
async fn frame(ws: &mut Ws) -> (u32, u64, serde_json::Value) {
    loop {
        match tokio::time::timeout(Duration::from_secs(5), ws.next()).await {
            Ok(Some(Ok(Message::Binary(b)))) => {
                assert_eq!(b[0], 1, "opcode");
                let sub = u32::from_le_bytes([b[1], b[2], b[3], b[4]]);
                let mut t = [0u8; 8];
                t.copy_from_slice(&b[5..13]);
                let v = serde_json::from_slice(&b[13..]).unwrap_or_default();
                return (sub, u64::from_le_bytes(t), v);
            }
            Ok(Some(Ok(_))) => continue,
            other => panic!("no frame: {other:?}"),
        }
    }
}

/// Every property the schema requires is there, with the schema's type.
fn conforms(schema: &serde_json::Value, v: &serde_json::Value) -> bool {
    let defs = &schema["$defs"];
    let check = |s: &serde_json::Value, v: &serde_json::Value| -> bool {
        let s = match s["$ref"].as_str() {
            Some(r) => &defs[r.rsplit('/').next().unwrap_or_default()],
            None => s,
        };
        match s["type"].as_str() {
            Some("object") => s["required"].as_array().is_some_and(|req| {
                req.iter()
                    .all(|k| v.get(k.as_str().unwrap_or_default()).is_some())
            }),
            Some("array") => v.as_array().is_some_and(|a| {
                s["maxItems"].as_u64().is_none_or(|n| a.len() as u64 == n)
                    && a.iter().all(|x| x.is_number())
            }),
            Some("integer") => v.is_u64() || v.is_i64(),
            Some("number") => v.is_number(),
            _ => true,
        }
    };
    check(schema, v)
        && schema["properties"]
            .as_object()
            .is_some_and(|p| p.iter().all(|(k, s)| check(s, &v[k])))
}

/// Contract: serverInfo with the run facts, advertise with every topic
/// (json, jsonschema; the schema fits the samples), subscribe, binary
/// frames in tick order, unsubscribe, two clients at once, and a third
/// that never reads costs the pipeline nothing.
#[test]
fn foxglove_clients_see_the_protocol_and_cost_the_pipeline_nothing() {
    let scenario = SHORT_SCENARIO.replace("duration_s = 6.0", "duration_s = 8.0");
    let (tmp, ns, pipeline) = running_pipeline("view", &scenario);
    let port = free_port();
    let v = view(&ns, port, &["--backlog", "64"]);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap_or_else(|e| panic!("{e}"));
    rt.block_on(async {
        let mut a = connect(port).await;
        let info = text(&mut a).await;
        assert_eq!(info["op"], "serverInfo", "{info}");
        assert_eq!(info["metadata"]["anticipate.rate_hz"], "100.0", "{info}");
        assert_eq!(info["metadata"]["namespace"], ns.as_str(), "{info}");
        let adv = text(&mut a).await;
        assert_eq!(adv["op"], "advertise");
        let channels = adv["channels"].as_array().cloned().unwrap_or_default();
        let topics: Vec<String> = channels
            .iter()
            .map(|c| c["topic"].as_str().unwrap_or_default().to_owned())
            .collect();
        for t in anticipate_contract::graph::Pipeline::REPORT.topics() {
            assert!(
                topics.contains(&format!("{ns}/{t}")),
                "{t} not advertised: {topics:?}"
            );
        }
        assert!(
            channels
                .iter()
                .all(|c| c["encoding"] == "json" && c["schemaEncoding"] == "jsonschema")
        );
        let chan = |t: &str| {
            channels
                .iter()
                .find(|c| c["topic"] == format!("{ns}/{t}"))
                .cloned()
                .unwrap_or_default()
        };
        let (drive, adaptive) = (chan("drive"), chan("adaptive"));
        let schema = |c: &serde_json::Value| -> serde_json::Value {
            serde_json::from_str(c["schema"].as_str().unwrap_or_default()).unwrap_or_default()
        };
        let sub = subscribe_msg(&[(7, &drive), (8, &adaptive)]);
        a.send(Message::Text(sub.into()))
            .await
            .unwrap_or_else(|e| panic!("{e}"));

        let mut b = connect(port).await;
        let _ = (text(&mut b).await, text(&mut b).await);
        b.send(Message::Text(subscribe_msg(&[(1, &drive)]).into()))
            .await
            .unwrap_or_else(|e| panic!("{e}"));
        // C subscribes to everything and never reads again.
        let mut c = connect(port).await;
        let _ = (text(&mut c).await, text(&mut c).await);
        let all: Vec<(u32, &serde_json::Value)> = channels
            .iter()
            .enumerate()
            .map(|(i, ch)| (i as u32, ch))
            .collect();
        c.send(Message::Text(subscribe_msg(&all).into()))
            .await
            .unwrap_or_else(|e| panic!("{e}"));

        let mut last = std::collections::HashMap::<u32, u64>::new();
        let mut n_drive = 0;
        while n_drive < 50 {
            let (sub, log_time, v) = frame(&mut a).await;
            assert!(sub == 7 || sub == 8, "sub {sub}");
            assert!(
                log_time > 1_600_000_000_000_000_000,
                "log time {log_time} is not Unix-epoch ns"
            );
            let tick = v["header"]["tick"]
                .as_u64()
                .unwrap_or_else(|| panic!("{v}"));
            if let Some(prev) = last.insert(sub, tick) {
                assert!(tick > prev, "sub {sub}: tick {tick} after {prev}");
            }
            let s = if sub == 7 {
                schema(&drive)
            } else {
                schema(&adaptive)
            };
            assert!(conforms(&s, &v), "{v} does not fit its schema {s}");
            n_drive += usize::from(sub == 7);
        }
        let (sub_b, _, _) = frame(&mut b).await;
        assert_eq!(sub_b, 1);
        a.send(Message::Text(
            r#"{"op":"unsubscribe","subscriptionIds":[7]}"#.into(),
        ))
        .await
        .unwrap_or_else(|e| panic!("{e}"));
        // Frames already queued may still come; after them, only adaptive.
        tokio::time::sleep(Duration::from_millis(500)).await;
        let mut later = Vec::new();
        while let Ok(Some(Ok(Message::Binary(f)))) =
            tokio::time::timeout(Duration::from_millis(200), a.next()).await
        {
            later.push(u32::from_le_bytes([f[1], f[2], f[3], f[4]]));
            if later.len() > 400 {
                break;
            }
        }
        let tail = &later[later.len().saturating_sub(20)..];
        assert!(
            !tail.is_empty() && tail.iter().all(|s| *s == 8),
            "after unsubscribe: {tail:?}"
        );
        drop(c);
    });
    let run = pipeline.wait();
    assert_success("the viewed pipeline", &run);
    let summary = read_json(&tmp.path().join("o/summary.json"));
    assert_eq!(summary["samples_lost"], 0, "{summary}");
    assert_eq!(summary["rows_incomplete"], 0, "{summary}");
    v.signal(rustix::process::Signal::INT);
    let out = v.wait();
    assert_success("view", &out);
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(said.contains("3 clients served"), "{said}");
}

fn subscribe_msg(subs: &[(u32, &serde_json::Value)]) -> String {
    let s: Vec<serde_json::Value> = subs
        .iter()
        .map(|(id, c)| serde_json::json!({"id": id, "channelId": c["id"]}))
        .collect();
    serde_json::json!({"op": "subscribe", "subscriptions": s}).to_string()
}

/// Debian's chromium (or chromium-browser), or None after saying the test skips.
fn browser() -> Option<&'static str> {
    let found = ["chromium", "chromium-browser"].into_iter().find(|b| {
        Command::new(b)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
    });
    if found.is_none() {
        skip("chromium", "not installed (apt-get install chromium)");
    }
    found
}

/// The page at `port` as headless `browser` leaves it after `wait` seconds
/// of live data (its DOM), and the number its title gives after `after`.
fn page_after(browser: &str, port: u16, wait: u32, after: &str) -> (String, u64) {
    let dom = Command::new(browser)
        .args(["--headless", "--no-sandbox", "--disable-gpu", "--dump-dom"])
        .arg(format!("http://127.0.0.1:{port}/?wait={wait}"))
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    let html = String::from_utf8_lossy(&dom.stdout).into_owned();
    let n = html
        .split(after)
        .nth(1)
        .and_then(|t| t.split(' ').next())
        .and_then(|n| n.parse::<u64>().ok())
        .unwrap_or(0);
    (html, n)
}

/// A screenshot of the page at `port` in headless `browser`, `height`
/// pixels high, after `wait` seconds of live data, written to `shot` (and
/// copied into `ANTICIPATE_SCREENSHOT_DIR`, if set); returns its bytes.
fn screenshot(browser: &str, port: u16, wait: u32, height: u32, shot: &std::path::Path) -> Vec<u8> {
    let out = Command::new(browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
            &format!("--window-size=1280,{height}"),
        ])
        .arg(format!("--screenshot={}", shot.display()))
        .arg(format!("http://127.0.0.1:{port}/?wait={wait}"))
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert_success("chromium --screenshot", &out);
    if let (Ok(dir), Some(name)) = (std::env::var("ANTICIPATE_SCREENSHOT_DIR"), shot.file_name()) {
        let _ = std::fs::copy(shot, std::path::Path::new(&dir).join(name));
    }
    std::fs::read(shot).unwrap_or_default()
}

/// Contract: the page served at `/` draws the live run in a real browser
/// (headless Chromium): it reports the ticks it drew in its title, and the
/// screenshot is written (docs/figures/view.png is one such, looked at).
#[test]
fn the_page_draws_the_live_run_in_a_real_browser() {
    let Some(browser) = browser() else {
        return;
    };
    let scenario = SHORT_SCENARIO.replace("duration_s = 6.0", "duration_s = 20.0");
    let (tmp, ns, pipeline) = running_pipeline("page", &scenario);
    let port = free_port();
    let v = view(&ns, port, &[]);
    // `?wait=S` holds the page's load event S seconds: S seconds of live data.
    let png = screenshot(browser, port, 4, 900, &tmp.path().join("view.png"));
    assert!(
        png.starts_with(b"\x89PNG") && png.len() > 20_000,
        "screenshot of {} bytes",
        png.len()
    );
    let (html, drawn) = page_after(browser, port, 3, "<title>anticipate view: ");
    // 3 s at 100 Hz: about 300 ticks (less when the browser starts slowly).
    assert!(
        drawn > 50,
        "the page drew {drawn} ticks:\n{}",
        &html[..html.len().min(2000)]
    );
    drop(v);
    drop(pipeline);
}

/// Contract (issue #26, item 5): with the camera the view advertises the
/// frames as Foxglove's `foxglove.RawImage` (protobuf, its schema as base64
/// text, which is the Foxglove SDK's) beside their `FrameHeader` (JSON), and
/// sends them thinned to `--frame-hz`: each picture decodes as a RawImage of
/// the camera's size after its header at the same log time, one in every
/// rate / frame-hz ticks.
#[test]
fn the_view_sends_the_camera_frames_as_foxglove_images_thinned() {
    use base64::Engine;
    use foxglove::{Decode, Encode};
    let (_tmp, ns, pipeline) = running_pipeline("view-cam", &camera_toml_for(8.0));
    let port = free_port();
    let v = view(&ns, port, &["--frame-hz", "20"]);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap_or_else(|e| panic!("{e}"));
    rt.block_on(async {
        let mut ws = connect(port).await;
        let info = text(&mut ws).await;
        assert_eq!(info["metadata"]["anticipate.camera"], "0.03", "{info}");
        let adv = text(&mut ws).await;
        let channels = adv["channels"].as_array().cloned().unwrap_or_default();
        let find = |suffix: &str| {
            channels
                .iter()
                .find(|c| {
                    c["topic"]
                        .as_str()
                        .is_some_and(|t| t == format!("{ns}{suffix}"))
                })
                .cloned()
                .unwrap_or_else(|| panic!("no {suffix} channel: {adv}"))
        };
        let (image, header) = (find("/frame"), find("/frame/header"));
        let theirs =
            foxglove::messages::RawImage::get_schema().unwrap_or_else(|| panic!("no schema"));
        assert_eq!(
            (
                &image["encoding"],
                &image["schemaName"],
                &image["schemaEncoding"]
            ),
            (
                &"protobuf".into(),
                &"foxglove.RawImage".into(),
                &"protobuf".into()
            ),
            "{image}"
        );
        let schema = base64::engine::general_purpose::STANDARD
            .decode(image["schema"].as_str().unwrap_or_default())
            .unwrap_or_default();
        assert_eq!(
            schema,
            theirs.data.as_ref(),
            "not the Foxglove SDK's schema"
        );
        assert_eq!(
            (&header["encoding"], &header["schemaName"]),
            (&"json".into(), &"anticipate::FrameHeader".into()),
            "{header}"
        );
        ws.send(Message::Text(
            subscribe_msg(&[(1, &header), (2, &image)]).into(),
        ))
        .await
        .unwrap_or_else(|e| panic!("{e}"));
        let mut ticks = Vec::new();
        let mut pending: Option<(u64, u64)> = None;
        while ticks.len() < 8 {
            let m = match tokio::time::timeout(Duration::from_secs(5), ws.next()).await {
                Ok(Some(Ok(Message::Binary(b)))) => b,
                Ok(Some(Ok(_))) => continue,
                other => panic!("no frame: {other:?}"),
            };
            let sub = u32::from_le_bytes([m[1], m[2], m[3], m[4]]);
            let mut t = [0u8; 8];
            t.copy_from_slice(&m[5..13]);
            let log_time = u64::from_le_bytes(t);
            if sub == 1 {
                let h: serde_json::Value = serde_json::from_slice(&m[13..]).unwrap_or_default();
                let tick = h["header"]["tick"]
                    .as_u64()
                    .unwrap_or_else(|| panic!("{h}"));
                assert_eq!(
                    (&h["width"], &h["stride"]),
                    (&640.into(), &640.into()),
                    "{h}"
                );
                pending = Some((tick, log_time));
                continue;
            }
            let img = foxglove::messages::RawImage::decode(&m[13..])
                .unwrap_or_else(|e| panic!("not a RawImage: {e}"));
            assert_eq!(
                (
                    img.width,
                    img.height,
                    img.step,
                    img.encoding.as_str(),
                    img.data.len()
                ),
                (640, 480, 640, "mono8", 640 * 480)
            );
            let (tick, at) = pending
                .take()
                .unwrap_or_else(|| panic!("a picture before its header"));
            assert_eq!(at, log_time, "header and picture at other times");
            ticks.push(tick);
        }
        // 100 Hz thinned to 20: one frame in 5 ticks at least (a lossy
        // reader may lose some, never send more).
        assert!(
            ticks.windows(2).all(|w| w[1] >= w[0] + 5),
            "ticks {ticks:?}"
        );
    });
    drop(v);
    drop(pipeline);
}

/// Contract: with the camera the page draws the frames too, with the
/// tracked and the true ball over them: it counts the frames it drew in its
/// title (checked in headless Chromium; the screenshot
/// docs/figures/view-camera.png is one such, looked at).
#[test]
fn the_page_draws_the_camera_frames_in_a_real_browser() {
    let Some(browser) = browser() else {
        return;
    };
    let (tmp, ns, pipeline) = running_pipeline("page-cam", &camera_toml_for(20.0));
    let port = free_port();
    let v = view(&ns, port, &[]);
    let (html, frames) = page_after(browser, port, 3, "ticks drawn, ");
    // 3 s at 10 frames a second: about 30 (fewer when the browser starts slowly).
    assert!(
        frames > 3,
        "the page drew {frames} frames:\n{}",
        &html[..html.len().min(2000)]
    );
    assert!(
        html.contains("id=\"camfig\"") && !html.contains("id=\"camfig\" hidden"),
        "the camera's figure is hidden"
    );
    let png = screenshot(browser, port, 3, 1300, &tmp.path().join("view-camera.png"));
    assert!(
        png.starts_with(b"\x89PNG"),
        "screenshot of {} bytes",
        png.len()
    );
    drop(v);
    drop(pipeline);
}

/// Contract (issue #40): the page says when the camera has lost the ball
/// and when it found it again, from `measured`'s flag: a 320 x 240 camera
/// that loses the ball at the change from 5 to 40 degrees (8 s) and finds it
/// again 3 s later (`simulate` of the same scenario: lost at 9.4 s, found
/// again at 12.3 s); the page's status line after 24 s counts both. (In
/// real time beside other live pipelines the run can miss ticks and part
/// from lock-step's: .ci/run saw the search still going 6 s after the loss
/// three times, so the page watches for 24 s, not 14.)
#[test]
fn the_page_says_when_the_ball_is_lost_and_found_again() {
    let Some(browser) = browser() else {
        return;
    };
    let scenario = "[time]\nduration_s = 30.0\n[world]\nsegments = [ { slope_deg = 5.0, duration_s = 8.0 }, { slope_deg = 40.0 } ]\n\
                    [camera]\nwidth = 320\nheight = 240\n[detector]\nmethod = \"peak-ratio\"\n";
    let (_tmp, ns, pipeline) = running_pipeline("page-lost", scenario);
    let port = free_port();
    let v = view(&ns, port, &[]);
    let (html, _) = page_after(browser, port, 24, "ticks drawn");
    let status = html
        .split("id=\"status\">")
        .nth(1)
        .and_then(|t| t.split('<').next())
        .unwrap_or_default()
        .to_owned();
    let count = |after: &str| {
        status
            .split(after)
            .nth(1)
            .and_then(|t| t.split('×').next())
            .and_then(|n| n.parse::<u64>().ok())
            .unwrap_or(0)
    };
    assert!(
        count("ball lost ") >= 1 && count("found again ") >= 1,
        "the page's status: {status:?}"
    );
    drop(v);
    drop(pipeline);
}

/// A WebSocket handshake to the view at `127.0.0.1:port` with `headers`
/// (and `query` after `/`): the HTTP status it was answered with (101 when
/// it was let in, whose first message must then be `serverInfo`).
async fn handshake(port: u16, query: &str, headers: &[(&str, &str)]) -> u16 {
    use tokio_tungstenite::tungstenite::Error;
    let mut req = format!("ws://127.0.0.1:{port}/{query}")
        .into_client_request()
        .unwrap_or_else(|e| panic!("{e}"));
    req.headers_mut().insert(
        "sec-websocket-protocol",
        HeaderValue::from_static("foxglove.websocket.v1"),
    );
    for (k, v) in headers {
        let name = tokio_tungstenite::tungstenite::http::HeaderName::from_bytes(k.as_bytes())
            .unwrap_or_else(|e| panic!("{e}"));
        req.headers_mut().insert(
            name,
            HeaderValue::from_str(v).unwrap_or_else(|e| panic!("{e}")),
        );
    }
    match tokio_tungstenite::connect_async(req).await {
        Ok((mut ws, resp)) => {
            let info = text(&mut ws).await;
            assert_eq!(info["op"], "serverInfo", "{info}");
            resp.status().as_u16()
        }
        Err(Error::Http(resp)) => resp.status().as_u16(),
        Err(e) => panic!("handshake with {headers:?}: {e}"),
    }
}

/// A plain HTTP/1.1 GET of `path` from `127.0.0.1:port` with `headers`
/// (each a whole header line): (status, body).
fn http_get(port: u16, path: &str, headers: &[&str]) -> (u16, String) {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap_or_else(|e| panic!("{e}"));
    let _ = s.set_read_timeout(Some(Duration::from_secs(10)));
    let mut req = format!("GET {path} HTTP/1.1\r\nConnection: close\r\n");
    for h in headers {
        req.push_str(h);
        req.push_str("\r\n");
    }
    req.push_str("\r\n");
    s.write_all(req.as_bytes())
        .unwrap_or_else(|e| panic!("{e}"));
    let mut resp = String::new();
    let _ = s.read_to_string(&mut resp);
    let status = resp
        .split(' ')
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("not an HTTP answer: {resp:?}"));
    let body = resp
        .split_once("\r\n\r\n")
        .map_or("", |(_, b)| b)
        .to_owned();
    (status, body)
}

/// Contract (issue #37, item 1): a page of another site cannot read the
/// view. A WebSocket whose `Origin` is not the view's own nor allowed
/// (`--allow-origin`), and any request whose `Host` names no address the
/// view listens on (a DNS-rebinding page), is answered 403 and counted;
/// the view's own page, an allowed origin and a desktop client (no
/// Origin) are let in. Real clients: tungstenite's handshake, plain HTTP.
#[test]
fn the_view_refuses_other_sites_pages_and_rebound_hosts() {
    let scenario = SHORT_SCENARIO.replace("duration_s = 6.0", "duration_s = 30.0");
    let (_tmp, ns, pipeline) = running_pipeline("view-origin", &scenario);
    let port = free_port();
    let v = view(&ns, port, &["--allow-origin", "https://app.foxglove.dev/"]);
    let own = format!("http://127.0.0.1:{port}");
    let host = format!("127.0.0.1:{port}");
    let rebound = format!("evil.example:{port}");
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap_or_else(|e| panic!("{e}"));
    rt.block_on(async {
        assert_eq!(handshake(port, "", &[]).await, 101, "a desktop client");
        assert_eq!(
            handshake(port, "", &[("origin", &own)]).await,
            101,
            "the view's page"
        );
        let fox = [("origin", "https://app.foxglove.dev")];
        assert_eq!(handshake(port, "", &fox).await, 101, "an allowed origin");
        for (what, headers) in [
            ("another site", vec![("origin", "https://evil.example")]),
            ("a sandboxed page", vec![("origin", "null")]),
            ("another port", vec![("origin", "http://127.0.0.1:1")]),
            ("a rebound name", vec![("host", rebound.as_str())]),
            (
                "a rebound page",
                vec![
                    ("host", rebound.as_str()),
                    ("origin", "http://evil.example:80"),
                ],
            ),
        ] {
            assert_eq!(
                handshake(port, "", &headers).await,
                403,
                "{what}: {headers:?}"
            );
        }
    });
    let (status, page) = http_get(port, "/", &[&format!("Host: {host}")]);
    assert_eq!(status, 200);
    assert!(page.contains("anticipate view"), "{page}");
    let (status, body) = http_get(port, "/", &[&format!("Host: {rebound}")]);
    assert_eq!((status, body.contains("Host")), (403, true), "{body}");
    let (status, _) = http_get(port, "/hold?s=0", &[&format!("Host: {rebound}")]);
    assert_eq!(status, 403, "/hold to a rebound name");
    let (status, _) = http_get(port, "/", &[]);
    assert_eq!(status, 403, "no Host at all");
    v.signal(rustix::process::Signal::INT);
    let out = v.wait();
    assert_success("view", &out);
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        said.contains(
            "8 requests refused (403): 5 for their Host, 3 for their Origin, 0 without the token"
        ),
        "{said}"
    );
    drop(pipeline);
}

/// Contract (issue #37, item 1): off loopback every request needs the
/// token the view prints, in the URL or as a bearer token. The view runs
/// in a network namespace of the test's own (only `lo` in it), listening
/// on every address; the test's client is a thread that enters it.
#[test]
fn off_loopback_the_view_needs_its_token() {
    if !rustix::process::geteuid().is_root() {
        skip(
            "root",
            "a network namespace for a view on 0.0.0.0 (unshare -n)",
        );
        return;
    }
    let ip = Command::new("ip").arg("-V").output();
    if !ip.is_ok_and(|o| o.status.success()) {
        skip(
            "ip (iproute2)",
            "to bring up lo in the test's network namespace",
        );
        return;
    }
    let scenario = SHORT_SCENARIO.replace("duration_s = 6.0", "duration_s = 30.0");
    let (tmp, ns, pipeline) = running_pipeline("view-token", &scenario);
    let port = 8765;
    let said_file = tmp.path().join("view.out");
    let mut cmd = Command::new("unshare");
    cmd.args([
        "-n",
        "sh",
        "-c",
        r#"ip link set lo up && exec "$0" "$@" > "$VIEW_OUT""#,
    ])
    .env("VIEW_OUT", &said_file)
    .arg(bin("anticipate"))
    .args([
        "view",
        "--namespace",
        &ns,
        "--host",
        "0.0.0.0",
        "--port",
        &port.to_string(),
    ]);
    let v = Proc::spawn("anticipate view (own netns)", cmd);
    // The token, from the first line the view prints.
    let t0 = Instant::now();
    let token = loop {
        let said = std::fs::read_to_string(&said_file).unwrap_or_default();
        if let Some(t) = said.split("?token=").nth(1) {
            break t
                .chars()
                .take_while(char::is_ascii_hexdigit)
                .collect::<String>();
        }
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "the view printed no token: {said:?}"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert_eq!(token.len(), 32, "{token}");
    // Only now: the process has left `unshare` (one pid, exec'd twice) for
    // the view, so it is in the namespace (opened at spawn, under load, it
    // was still the host's).
    let netns = std::fs::File::open(format!("/proc/{}/ns/net", v.pid()))
        .unwrap_or_else(|e| panic!("the view's network namespace: {e}"));
    let answers = std::thread::scope(|s| {
        s.spawn(|| {
            rustix::thread::move_into_link_name_space(
                std::os::fd::AsFd::as_fd(&netns),
                Some(rustix::thread::LinkNameSpaceType::Network),
            )
            .unwrap_or_else(|e| panic!("setns: {e}"));
            let t0 = Instant::now();
            while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
                assert!(
                    t0.elapsed() < Duration::from_secs(15),
                    "view never listened"
                );
                std::thread::sleep(Duration::from_millis(50));
            }
            let host = format!("Host: 127.0.0.1:{port}");
            let bearer = format!("Authorization: Bearer {token}");
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .unwrap_or_else(|e| panic!("{e}"));
            let ws = rt.block_on(async {
                [
                    handshake(port, "", &[]).await,
                    handshake(port, "?token=0123", &[]).await,
                    handshake(port, &format!("?token={token}"), &[]).await,
                ]
            });
            [
                http_get(port, "/", &[&host]).0,
                http_get(port, &format!("/?token={token}"), &[&host]).0,
                http_get(port, "/", &[&host, &bearer]).0,
                http_get(port, &format!("/hold?s=0&token={token}"), &[&host]).0,
                ws[0],
                ws[1],
                ws[2],
            ]
        })
        .join()
        .unwrap_or_else(|_| panic!("the client thread panicked"))
    });
    assert_eq!(answers, [403, 200, 200, 204, 403, 403, 101]);
    v.signal(rustix::process::Signal::INT);
    let out = v.wait();
    assert_success("view", &out);
    let said = std::fs::read_to_string(&said_file).unwrap_or_default();
    assert!(
        said.contains(
            "3 requests refused (403): 0 for their Host, 0 for their Origin, 3 without the token"
        ),
        "{said}"
    );
    drop(pipeline);
}

/// Serves `page` at every path of a listener of its own on 127.0.0.1 (a
/// site other than the view: another port is another origin) until the
/// returned flag is set; `/slow` answers after 3 s, so that a page that
/// loads it holds its load event while its script works.
fn other_site(page: String) -> (u16, std::sync::Arc<std::sync::atomic::AtomicBool>) {
    use std::io::{Read, Write};
    use std::sync::atomic::Ordering;
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap_or_else(|e| panic!("{e}"));
    let port = l
        .local_addr()
        .map(|a| a.port())
        .unwrap_or_else(|e| panic!("{e}"));
    let _ = l.set_nonblocking(true);
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let done = std::sync::Arc::clone(&stop);
    std::thread::spawn(move || {
        while !done.load(Ordering::Relaxed) {
            let Ok((mut s, _)) = l.accept() else {
                std::thread::sleep(Duration::from_millis(20));
                continue;
            };
            let page = page.clone();
            std::thread::spawn(move || {
                let _ = s.set_nonblocking(false);
                let mut buf = [0u8; 4096];
                let n = s.read(&mut buf).unwrap_or(0);
                let slow = String::from_utf8_lossy(&buf[..n]).starts_with("GET /slow");
                if slow {
                    std::thread::sleep(Duration::from_secs(3));
                }
                let body = if slow { String::new() } else { page };
                let _ = write!(
                    s,
                    "HTTP/1.1 200 OK\r\nContent-Type: text/html\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
                    body.len()
                );
            });
        }
    });
    (port, stop)
}

/// Contract (issue #37, item 1), in a real browser: a page of another
/// origin that opens a WebSocket to the view (what a site in another tab
/// would do) is refused, and the view counts it; the same browser on the
/// view's own page is let in (the page tests above draw the live run).
#[test]
fn a_page_of_another_origin_cannot_read_the_view_in_a_real_browser() {
    let Some(browser) = browser() else {
        return;
    };
    let scenario = SHORT_SCENARIO.replace("duration_s = 6.0", "duration_s = 30.0");
    let (_tmp, ns, pipeline) = running_pipeline("view-cswsh", &scenario);
    let port = free_port();
    let v = view(&ns, port, &[]);
    let page = format!(
        r#"<!doctype html><html><head><title>pending</title></head><body><script>
const ws = new WebSocket("ws://127.0.0.1:{port}/", ["foxglove.websocket.v1"]);
ws.onmessage = (m) => {{ document.title = "read: " + String(m.data).slice(0, 40); }};
ws.onerror = () => {{ if (document.title === "pending") document.title = "refused"; }};
</script><img src="/slow" alt=""></body></html>"#
    );
    let (site, stop) = other_site(page);
    let dom = Command::new(browser)
        .args(["--headless", "--no-sandbox", "--disable-gpu", "--dump-dom"])
        .args(["--disable-background-networking", "--no-first-run"])
        .arg(format!("http://127.0.0.1:{site}/"))
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let html = String::from_utf8_lossy(&dom.stdout).into_owned();
    assert!(
        html.contains("<title>refused</title>"),
        "the other site's page read the view:\n{}",
        &html[..html.len().min(800)]
    );
    v.signal(rustix::process::Signal::INT);
    let out = v.wait();
    assert_success("view", &out);
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(said.contains("1 for their Origin"), "{said}");
    drop(pipeline);
}
