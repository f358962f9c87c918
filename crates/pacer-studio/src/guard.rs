//! What [`crate::serve`] puts between the network and the [`crate::router`]: the accept loop
//! with its connection cap and header timeout, and the request guard (Host, Origin,
//! Content-Type, body deadline) that keeps other web pages and slow clients out.
//!
//! The accept loop is our own, on hyper's HTTP/1 connection builder, because `axum::serve`
//! sets neither a header-read timeout (it gives hyper no timer) nor a cap on connections, and
//! offers no hook for either. The body deadline is the guard's: tower-http's body timeout
//! resets at every frame, so a client that sends one byte every few seconds would never meet
//! it; the guard reads the whole body under one deadline instead (every route buffers its body
//! anyway).

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use axum::body::Body;
use axum::extract::{Request, State};
use axum::http::{header, Method, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::Router;
use hyper_util::rt::{TokioIo, TokioTimer};
use tower::ServiceExt;

/// Time a client has to send a request's line and headers, from the connection's start (or
/// the end of its previous request).
pub const DEFAULT_HEADER_TIMEOUT: Duration = Duration::from_secs(10);

/// Time a client has to send a request's whole body, once its headers are in.
pub const DEFAULT_BODY_TIMEOUT: Duration = Duration::from_secs(30);

/// Connections served at once; more wait in the listen backlog until one ends.
pub const DEFAULT_MAX_CONNECTIONS: usize = 128;

/// How long the server waits for slow clients, and how many it serves at once.
#[derive(Debug, Clone, Copy)]
pub struct ServeLimits {
    /// See [`DEFAULT_HEADER_TIMEOUT`].
    pub header_timeout: Duration,
    /// See [`DEFAULT_BODY_TIMEOUT`].
    pub body_timeout: Duration,
    /// See [`DEFAULT_MAX_CONNECTIONS`].
    pub max_connections: usize,
}

impl Default for ServeLimits {
    fn default() -> Self {
        ServeLimits {
            header_timeout: DEFAULT_HEADER_TIMEOUT,
            body_timeout: DEFAULT_BODY_TIMEOUT,
            max_connections: DEFAULT_MAX_CONNECTIONS,
        }
    }
}

/// The local address a request came in on (the bound address as served: with `--host
/// 0.0.0.0` it is the interface's own address).
#[derive(Debug, Clone, Copy)]
struct ServedAt(SocketAddr);

#[derive(Clone, Copy)]
struct GuardConfig {
    max_body: usize,
    body_timeout: Duration,
}

/// Accepts connections on `listener` for ever, each served by `app` behind the guard.
pub(crate) async fn accept_loop(
    listener: tokio::net::TcpListener,
    app: Router,
    max_body: usize,
    limits: ServeLimits,
) -> std::io::Result<()> {
    let app = app.layer(axum::middleware::from_fn_with_state(
        GuardConfig {
            max_body,
            body_timeout: limits.body_timeout,
        },
        guard,
    ));
    let mut http = hyper::server::conn::http1::Builder::new();
    http.timer(TokioTimer::new())
        .header_read_timeout(limits.header_timeout);
    let slots = Arc::new(tokio::sync::Semaphore::new(limits.max_connections.max(1)));
    loop {
        let slot = slots
            .clone()
            .acquire_owned()
            .await
            .expect("the semaphore is never closed");
        let stream = match listener.accept().await {
            Ok((s, _)) => s,
            Err(e) => {
                // Out of file descriptors and the like: wait, as axum::serve does.
                tracing::warn!("cannot accept a connection: {e}");
                tokio::time::sleep(Duration::from_millis(100)).await;
                continue;
            }
        };
        let Ok(local) = stream.local_addr() else {
            continue;
        };
        let app = app.clone();
        let service = hyper::service::service_fn(move |mut req: Request<hyper::body::Incoming>| {
            req.extensions_mut().insert(ServedAt(local));
            app.clone().oneshot(req.map(Body::new))
        });
        let conn = http.serve_connection(TokioIo::new(stream), service);
        tokio::spawn(async move {
            if let Err(e) = conn.await {
                tracing::debug!("connection from {local}: {e}");
            }
            drop(slot);
        });
    }
}

fn refuse(status: StatusCode, msg: String) -> Response {
    tracing::debug!("{status}: {msg}");
    (status, axum::Json(serde_json::json!({ "error": msg }))).into_response()
}

/// The `host:port` names this connection may be addressed by.
fn allowed_hosts(local: SocketAddr) -> Vec<String> {
    let port = local.port();
    let mut names = vec![
        local.to_string(),
        format!("localhost:{port}"),
        format!("127.0.0.1:{port}"),
        format!("[::1]:{port}"),
    ];
    if port == 80 {
        let bare: Vec<String> = names
            .iter()
            .filter_map(|n| n.strip_suffix(":80").map(str::to_string))
            .collect();
        names.extend(bare);
    }
    names
}

/// Content types a state-changing request may carry: none of them is one a page of another
/// site can send without the browser asking the server first (CORS preflight), which this
/// server never grants.
const ALLOWED_TYPES: [&str; 5] = [
    "application/json",
    "application/octet-stream",
    "application/zip",
    "image/png",
    "image/jpeg",
];

async fn guard(State(cfg): State<GuardConfig>, req: Request, next: Next) -> Response {
    let Some(ServedAt(local)) = req.extensions().get::<ServedAt>().copied() else {
        return refuse(
            StatusCode::INTERNAL_SERVER_ERROR,
            "the request has no local address".into(),
        );
    };
    let allowed = allowed_hosts(local);
    let is_allowed = |h: &str| allowed.iter().any(|a| a.eq_ignore_ascii_case(h));
    let expected = format!("{local} or localhost:{}", local.port());

    let host = req
        .uri()
        .authority()
        .map(|a| a.as_str().to_string())
        .or_else(|| {
            req.headers()
                .get(header::HOST)
                .map(|h| String::from_utf8_lossy(h.as_bytes()).into_owned())
        });
    match host {
        None => {
            return refuse(
                StatusCode::FORBIDDEN,
                format!("the request has no Host header: the studio answers requests to {expected} only"),
            )
        }
        Some(h) if !is_allowed(&h) => {
            return refuse(
                StatusCode::FORBIDDEN,
                format!("Host {h:?} is not this studio's address ({expected}): requests through another name are refused"),
            )
        }
        Some(_) => {}
    }
    if let Some(origin) = req.headers().get(header::ORIGIN) {
        let origin = String::from_utf8_lossy(origin.as_bytes()).into_owned();
        let ok = origin
            .get(..7)
            .is_some_and(|s| s.eq_ignore_ascii_case("http://"))
            && is_allowed(&origin[7..]);
        if !ok {
            return refuse(
                StatusCode::FORBIDDEN,
                format!("Origin {origin:?} is not this studio's page (http://{expected}): requests from other sites are refused"),
            );
        }
    }
    let changes = [Method::POST, Method::PUT, Method::DELETE, Method::PATCH].contains(req.method());
    if changes {
        let ctype = req
            .headers()
            .get(header::CONTENT_TYPE)
            .map(|v| String::from_utf8_lossy(v.as_bytes()).into_owned());
        let media = ctype.as_deref().map(|c| {
            c.split(';')
                .next()
                .unwrap_or("")
                .trim()
                .to_ascii_lowercase()
        });
        if !media.as_deref().is_some_and(|m| ALLOWED_TYPES.contains(&m)) {
            let got = ctype.map_or_else(|| "none".to_string(), |c| format!("{c:?}"));
            return refuse(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                format!(
                    "{} needs Content-Type: application/json (or application/octet-stream for uploads), not {got}",
                    req.method()
                ),
            );
        }
    }

    // The whole body under one deadline; a body over the limit is refused as the routes do.
    let (parts, body) = req.into_parts();
    let bytes = match tokio::time::timeout(
        cfg.body_timeout,
        axum::body::to_bytes(body, cfg.max_body),
    )
    .await
    {
        Err(_) => {
            return refuse(
                StatusCode::REQUEST_TIMEOUT,
                format!(
                    "the request body did not arrive within {} s",
                    cfg.body_timeout.as_secs_f64()
                ),
            )
        }
        Ok(Err(e)) => {
            let mut cause: Option<&(dyn std::error::Error + 'static)> = Some(&e);
            let mut too_large = false;
            while let Some(c) = cause {
                too_large |= c.is::<http_body_util::LengthLimitError>();
                cause = c.source();
            }
            return if too_large {
                refuse(
                    StatusCode::PAYLOAD_TOO_LARGE,
                    format!(
                        "the request is over the studio's limit of {} bytes",
                        cfg.max_body
                    ),
                )
            } else {
                refuse(
                    StatusCode::BAD_REQUEST,
                    format!("cannot read the request: {e}"),
                )
            };
        }
        Ok(Ok(b)) => b,
    };
    next.run(Request::from_parts(parts, Body::from(bytes)))
        .await
}
