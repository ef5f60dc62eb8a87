//! The echo agent of `bench/transport_floor.py`, in Rust on Zenoh's own crate.
//!
//!     swarm-floor-echo --connect EP --mode peer|client --run-id RUN --uav U --timeout-s T
//!
//! The same keys, message sizes and order as the Python echo agent: for each measurement of
//! UAV U (on the measurement subscriber's thread) it drains its predecessor's states, then
//! puts a command (790 B) and a state (90 B) that carry the tick (`<q`) and padding. It exits
//! 0 on the plant's run summary, 3 when the plant's liveliness token is gone 15 s or the timeout
//! passes, 2 on bad arguments or a session that cannot open.

use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;
use zenoh::{Config, Wait};

const COMMAND_B: usize = 790;
const STATE_B: usize = 90;
const PLANT_GONE_S: f64 = 15.0;

struct Args {
    connect: String,
    mode: String,
    run_id: String,
    uav: u32,
    timeout_s: f64,
}

fn parse_args() -> Result<Args, String> {
    let mut it = std::env::args().skip(1);
    let (mut connect, mut mode, mut run_id) = (None, "peer".to_string(), None);
    let (mut uav, mut timeout_s) = (None, 300.0);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{flag}: a value is required"));
        match flag.as_str() {
            "--connect" => connect = Some(value()?),
            "--mode" => mode = value()?,
            "--run-id" => run_id = Some(value()?),
            "--uav" => {
                let v = value()?;
                uav = Some(v.parse::<u32>().ok().filter(|u| *u >= 1).ok_or_else(|| {
                    format!("--uav: got {v:?}; allowed: an integer >= 1")
                })?)
            }
            "--timeout-s" => {
                let v = value()?;
                timeout_s = v.parse::<f64>().ok().filter(|t| *t > 0.0).ok_or_else(|| {
                    format!("--timeout-s: got {v:?}; allowed: a number > 0")
                })?
            }
            other => return Err(format!("unknown argument {other:?}")),
        }
    }
    if mode != "peer" && mode != "client" {
        return Err(format!("--mode: got {mode:?}; allowed: peer, client"));
    }
    Ok(Args {
        connect: connect.ok_or("--connect is required")?,
        mode,
        run_id: run_id.ok_or("--run-id is required")?,
        uav: uav.ok_or("--uav is required")?,
        timeout_s,
    })
}

/// swarm/transport.py's make_config: mode, the router's endpoint, no multicast, 1 s lease.
fn config(a: &Args) -> Result<Config, String> {
    let mut c = Config::default();
    let quoted = |s: &str| format!("\"{s}\"");
    for (key, value) in [
        ("mode", quoted(&a.mode)),
        ("scouting/multicast/enabled", "false".into()),
        ("connect/endpoints", format!("[{}]", quoted(&a.connect))),
        ("connect/timeout_ms", "30000".into()),
        ("connect/exit_on_failure", "true".into()),
        ("transport/link/tx/lease", "1000".into()),
    ] {
        c.insert_json5(key, &value).map_err(|e| format!("zenoh config {key}: {e}"))?;
    }
    Ok(c)
}

fn tick_of(payload: &[u8]) -> Option<i64> {
    Some(i64::from_le_bytes(payload.get(..8)?.try_into().ok()?))
}

fn with_tick(k: i64, len: usize) -> Vec<u8> {
    let mut v = vec![0u8; len];
    v[..8].copy_from_slice(&k.to_le_bytes());
    v
}

fn run(a: Args) -> Result<i32, String> {
    let (run, u) = (a.run_id.as_str(), a.uav);
    let session = zenoh::open(config(&a)?).wait().map_err(|e| format!("zenoh open: {e}"))?;
    let publisher = |key: String| {
        session
            .declare_publisher(key)
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(|e| format!("publisher: {e}"))
    };
    let command = publisher(format!("swarm/{run}/uav/{u}/command"))?;
    let state = publisher(format!("swarm/{run}/uav/{u}/state"))?;
    let done = Arc::new(AtomicBool::new(false));
    let done_cb = done.clone();
    let _summary = session
        .declare_subscriber(format!("swarm/{run}/plant/summary"))
        .callback(move |_| done_cb.store(true, Ordering::SeqCst))
        .wait()
        .map_err(|e| format!("subscriber: {e}"))?;
    let states = if u > 1 {
        let key = format!("swarm/{run}/uav/{}/state", u - 1);
        Some(session.declare_subscriber(key).wait().map_err(|e| format!("subscriber: {e}"))?)
    } else {
        None
    };
    let _measurements = session
        .declare_subscriber(format!("swarm/{run}/uav/{u}/measurement"))
        .callback(move |sample| {
            if let Some(states) = &states {
                while let Ok(Some(s)) = states.try_recv() {
                    std::hint::black_box(tick_of(&s.payload().to_bytes())); // read, then dropped
                }
            }
            if let Some(k) = tick_of(&sample.payload().to_bytes()) {
                let _ = command.put(with_tick(k, COMMAND_B)).wait();
                let _ = state.put(with_tick(k, STATE_B)).wait();
            }
        })
        .wait()
        .map_err(|e| format!("subscriber: {e}"))?;
    // When the plant's token vanished (ms since start), or -1 while it is alive.
    let t0 = Instant::now();
    let gone_ms = Arc::new(AtomicI64::new(-1));
    let gone_cb = gone_ms.clone();
    let _plant = session
        .liveliness()
        .declare_subscriber(format!("swarm/{run}/alive/plant"))
        .history(true)
        .callback(move |s| {
            let v = if s.kind() == SampleKind::Put { -1 } else { t0.elapsed().as_millis() as i64 };
            gone_cb.store(v, Ordering::SeqCst);
        })
        .wait()
        .map_err(|e| format!("liveliness: {e}"))?;
    // After the subscriptions, as agents/agent.py.
    let _token = session
        .liveliness()
        .declare_token(format!("swarm/{run}/alive/uav/{u}"))
        .wait()
        .map_err(|e| format!("token: {e}"))?;
    let t_end = t0 + Duration::from_secs_f64(a.timeout_s);
    let code = loop {
        if done.load(Ordering::SeqCst) {
            break 0;
        }
        let gone = gone_ms.load(Ordering::SeqCst);
        let now = Instant::now();
        if now >= t_end || (gone >= 0 && (now - t0).as_secs_f64() - gone as f64 / 1e3 > PLANT_GONE_S) {
            break 3;
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    drop((_token, _plant, _measurements, _summary));
    session.close().wait().map_err(|e| format!("zenoh close: {e}"))?;
    Ok(code)
}

fn main() {
    let code = match parse_args().and_then(run) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("swarm-floor-echo: error: {e}");
            2
        }
    };
    std::process::exit(code);
}
