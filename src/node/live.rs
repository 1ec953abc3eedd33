//! `node --foxglove PORT`: the node's live view in Foxglove, over the
//! Foxglove SDK's WebSocket server. The channels are run.mcap's (the same
//! topics, schemas and builders, [`crate::report::foxglove`]), on a context
//! of their own that only the server reads.
//!
//! Nothing is encoded for a channel no client subscribes to, and the worker
//! logs a scan's messages after its pose is on DDS: a scan that arrives
//! meanwhile waits, so the node's latency figure includes the view's cost.
//! The SDK queues the messages per client and a tokio task of its own sends
//! them, so a slow viewer loses messages, never the robot's pose.

use super::core::{NodeCore, NodeError};
use super::dds::unix_now;
use super::msg::Time;
use crate::geom::PoseXYT;
use crate::pipeline::StationRecord;
use crate::report::foxglove::{
    Channels, DrawingAt, DrawingStream, covariance_of, laser_scan, pose_in_map, robot_frames,
    verdict,
};
use crate::track::TrackPoint;
use foxglove::messages::Timestamp;
use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{Context, WebSocketServer, WebSocketServerHandle};
use std::collections::BTreeSet;
use std::net::{IpAddr, SocketAddr};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// The topics whose state a client that subscribes late must still get:
/// they are logged again when one subscribes.
const STATE_TOPICS: [&str; 2] = ["/drawing", "/plan"];

/// Sets the flag when a client subscribes to a state topic.
struct Resend(Arc<AtomicBool>);

impl ServerListener for Resend {
    fn on_subscribe(&self, _client: Client, channel: ChannelView) {
        if STATE_TOPICS.contains(&channel.topic()) {
            self.0.store(true, Ordering::Release);
        }
    }
}

/// The live view: the WebSocket server and what the worker logs to it.
pub struct LiveView {
    /// The channels and the server hold it weakly: it lives here.
    _ctx: Arc<Context>,
    ch: Channels,
    server: Option<WebSocketServerHandle>,
    addr: SocketAddr,
    resend: Arc<AtomicBool>,
    /// Walls a verify flagged off-plan: drawn so from then on.
    flagged: BTreeSet<String>,
    /// The build step last drawn.
    step: Option<usize>,
    /// `/drawing` as last sent: each message carries the changes, a client
    /// that subscribes gets a snapshot (made with the first drawing: the
    /// project comes with the core).
    drawing: Option<DrawingStream>,
}

impl LiveView {
    /// Starts the server on `bind:port` (port 0: a free one).
    pub fn start(bind: IpAddr, port: u16) -> Result<LiveView, NodeError> {
        let ctx = Context::new();
        let ch = Channels::new(&ctx);
        let resend = Arc::new(AtomicBool::new(false));
        // The SDK joins host and port as "host:port": an IPv6 host needs brackets.
        let host = match bind {
            IpAddr::V4(a) => a.to_string(),
            IpAddr::V6(a) => format!("[{a}]"),
        };
        let server = WebSocketServer::new()
            .name("plansight node")
            .context(&ctx)
            .bind(host, port)
            .listener(Arc::new(Resend(resend.clone())))
            .start_blocking()
            .map_err(|e| NodeError::Foxglove(format!("{}: {e}", SocketAddr::new(bind, port))))?;
        let addr = SocketAddr::new(bind, server.port());
        Ok(LiveView {
            _ctx: ctx,
            ch,
            server: Some(server),
            addr,
            resend,
            flagged: BTreeSet::new(),
            step: None,
            drawing: None,
        })
    }

    /// Where the server listens.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The time of the view: the last scan's stamp (the scans' clock, as in
    /// run.mcap), the node's clock before the first.
    fn now(core: &NodeCore) -> Timestamp {
        let t = core.last_scan().map_or_else(unix_now, |s| s.0);
        Timestamp::saturating_from_epoch_secs_f64(t)
    }

    /// `/drawing` at the core's build step (with `record`'s measured walls
    /// and reflectors when it is the step's verify): the changes since the
    /// last message, or a snapshot when `snapshot`.
    fn draw(&mut self, core: &NodeCore, record: Option<&StationRecord>, snapshot: bool) {
        let (project, k) = (core.project(), core.step());
        let ts = Self::now(core);
        let record = record.filter(|r| r.index == k);
        if self.ch.drawing.has_sinks() {
            let off_plan: BTreeSet<&str> = self.flagged.iter().map(String::as_str).collect();
            let at = DrawingAt {
                k,
                record,
                off_plan: &off_plan,
                as_built: &[],
            };
            let stream = (self.drawing).get_or_insert_with(|| DrawingStream::new(project));
            let update = stream.update(project, &at, snapshot, ts);
            self.ch.drawing.log_with_time(&update, ts);
        } else if let Some(stream) = &mut self.drawing {
            // Nobody got this state: the next client starts from a snapshot.
            stream.resync();
        }
    }

    /// `/plan`: the current task's planned pose (none when all are built).
    fn plan(&mut self, core: &NodeCore) {
        let (project, k) = (core.project(), core.step());
        let ts = Self::now(core);
        if let Some(t) = project.tasks.get(k)
            && self.ch.plan.has_sinks()
        {
            let planned = pose_in_map(&PoseXYT::from(&t.planned), ts);
            self.ch.plan.log_with_time(&planned, ts);
        }
    }

    /// Logs the state again when a client subscribed to it (the whole
    /// drawing: a snapshot), or when the build step moved (`~/built`: what
    /// changed).
    pub fn refresh(&mut self, core: &NodeCore) {
        let asked = self.resend.swap(false, Ordering::AcqRel);
        if asked || self.step != Some(core.step()) {
            self.step = Some(core.step());
            let record = core.last_record().cloned();
            self.draw(core, record.as_ref(), asked);
            self.plan(core);
        }
    }

    /// One tracked scan (`stamp`: its header's): `/scan`, and with a pose
    /// `/tf` (`map → base_link → laser`), `/pose`; `/pose_covariance` (its
    /// deletion while LOST). Stamped as the scan is, to the nanosecond.
    pub fn scan(&mut self, core: &NodeCore, point: &TrackPoint, stamp: Time) {
        let ts = u32::try_from(stamp.sec)
            .ok()
            .and_then(|sec| Timestamp::new_checked(sec, stamp.nanosec))
            .unwrap_or_else(|| Timestamp::saturating_from_epoch_secs_f64(point.time));
        if self.ch.scan.has_sinks()
            && let Some((_, s)) = core.last_scan()
        {
            self.ch.scan.log_with_time(&laser_scan(s, ts), ts);
        }
        if let Some(q) = &point.pose {
            if self.ch.tf.has_sinks() {
                let frames = robot_frames(q, &core.project().lidar.mount, ts);
                self.ch.tf.log_with_time(&frames, ts);
            }
            if self.ch.pose.has_sinks() {
                self.ch.pose.log_with_time(&pose_in_map(q, ts), ts);
            }
        }
        if self.ch.covariance.has_sinks() {
            let c = covariance_of(point.pose.as_ref(), point.covariance.as_ref(), ts);
            self.ch.covariance.log_with_time(&c, ts);
        }
    }

    /// A `~/verify`: its `/verdict` log, and `/drawing` with the walls it
    /// measured and any it flagged off-plan.
    pub fn verified(&mut self, core: &NodeCore) {
        let Some(r) = core.last_record() else {
            return;
        };
        let ts = Self::now(core);
        self.flagged
            .extend(r.walls_excluded.iter().map(|e| e.id.clone()));
        if self.ch.verdict.has_sinks() {
            self.ch.verdict.log_with_time(&verdict(r, ts), ts);
        }
        let r = r.clone();
        self.draw(core, Some(&r), false);
    }
}

impl Drop for LiveView {
    fn drop(&mut self) {
        if let Some(s) = self.server.take() {
            // Closes the clients' connections; nothing to wait for.
            drop(s.stop());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn port_0_picks_a_free_port_and_a_port_in_use_is_an_error_naming_it() {
        let lo = IpAddr::from([127, 0, 0, 1]);
        let first = LiveView::start(lo, 0).unwrap_or_else(|e| panic!("{e}"));
        let port = first.addr().port();
        assert_ne!(port, 0);
        match LiveView::start(lo, port) {
            Ok(_) => panic!("two servers on port {port}"),
            Err(e) => {
                let e = e.to_string();
                assert!(e.contains(&format!("127.0.0.1:{port}")), "{e}");
                assert!(e.contains("in use"), "{e}");
            }
        }
    }
}
