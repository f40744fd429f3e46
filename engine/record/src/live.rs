//! The live view of `wbmpc run --live`: a Foxglove WebSocket server (the `foxglove` crate's, protocol
//! `foxglove.websocket.v1`) on 127.0.0.1 that serves the recording's channels while the run goes. The
//! recorder's logging thread hands it the same encoded messages it writes to the MCAP; a client that is
//! slow loses its oldest messages (the server's per-client queue), the run never waits. Messages that
//! are sent once at the start (the URDF, the static transforms, the world) are sent again every
//! `LATCHED_EVERY`, so a viewer that connects mid-run sees the robot and the world too. The server's
//! clock (the Time capability) is the simulation time.
use crate::schema::{ChannelSpec, AT_START};
use crate::RecordError;
use foxglove::websocket::Capability;
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How often the messages written once at the start are sent again to the live clients.
pub const LATCHED_EVERY: Duration = Duration::from_secs(1);

/// The default port of `--live` (Foxglove's default for a WebSocket connection).
pub const DEFAULT_PORT: u16 = 8765;

/// A running live server and its channels.
pub struct LiveServer {
    /// owns the channels: they close when it is dropped
    _context: Arc<Context>,
    handle: Option<foxglove::WebSocketServerHandle>,
    port: u16,
    channels: BTreeMap<&'static str, Arc<RawChannel>>,
    latched: Vec<(&'static str, Vec<u8>)>,
    latched_sent: Instant,
}

impl LiveServer {
    /// Serve `channels` on 127.0.0.1:`port` (0: any free port; `port()` says which).
    pub fn start(
        port: u16,
        channels: &[ChannelSpec],
        name: &str,
    ) -> Result<LiveServer, RecordError> {
        let err = |m: String| RecordError::Live { port, message: m };
        let ctx = Context::new();
        let mut by_topic = BTreeMap::new();
        for c in channels {
            let schema = Schema::new(
                c.schema_name.clone(),
                c.schema_encoding.clone(),
                c.schema_data.clone(),
            );
            let channel = ChannelBuilder::new(c.topic)
                .context(&ctx)
                .message_encoding(c.message_encoding.clone())
                .schema(schema)
                .build_raw()
                .map_err(|e| err(e.to_string()))?;
            by_topic.insert(c.topic, channel);
        }
        let handle = WebSocketServer::new()
            .name(name)
            .bind("127.0.0.1", port)
            .capabilities([Capability::Time])
            .context(&ctx)
            .start_blocking()
            .map_err(|e| err(e.to_string()))?;
        Ok(LiveServer {
            _context: ctx,
            port: handle.port(),
            handle: Some(handle),
            channels: by_topic,
            latched: Vec::new(),
            latched_sent: Instant::now(),
        })
    }

    /// The port the server listens on.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// Send one message (already encoded as its channel says) with log time `log_time_ns`.
    pub fn publish(&mut self, topic: &'static str, data: &[u8], log_time_ns: u64) {
        if let Some(c) = self.channels.get(topic) {
            c.log_with_meta(data, PartialMetadata::with_log_time(log_time_ns));
        }
        if AT_START.contains(&topic) {
            self.latched.push((topic, data.to_vec()));
        }
    }

    /// The simulation time reached (the clients' clock), and the messages of the start again when
    /// `LATCHED_EVERY` has passed.
    pub fn tick(&mut self, log_time_ns: u64) {
        if let Some(h) = &self.handle {
            h.broadcast_time(log_time_ns);
        }
        if self.latched_sent.elapsed() >= LATCHED_EVERY {
            self.latched_sent = Instant::now();
            for (topic, data) in &self.latched {
                if let Some(c) = self.channels.get(topic) {
                    c.log_with_meta(data, PartialMetadata::with_log_time(log_time_ns));
                }
            }
        }
    }

    /// Close the connections and stop the server (waits for the server's tasks).
    pub fn stop(&mut self) {
        if let Some(h) = self.handle.take() {
            h.stop().wait_blocking();
        }
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        self.stop();
    }
}
