//! The live view of `stack run --live [HOST:PORT]`: the logger serves the same streams it writes
//! to MCAP (the JSON streams and the 3D view's Foxglove channels) over the Foxglove WebSocket
//! protocol, with the Foxglove SDK's server, so that Foxglove (Open connection -> Foxglove
//! WebSocket, `ws://HOST:PORT`) shows the run while it runs.
//!
//! It lives in the logger process, never in the rt-loop: a viewer that connects, subscribes or
//! drops touches only the logger's own loop (the SDK's server runs on its own threads and only
//! encodes a channel's messages for its subscribers). Loopback by default
//! ([`DEFAULT_ADDRESS`]).

use std::sync::Arc;

use foxglove::{Context, RawChannel, Schema, WebSocketServer, WebSocketServerHandle};
use serde::Serialize;

use crate::foxglove_scene::ChannelSchema;

/// The address `--live` serves on without a value: loopback, Foxglove's usual port.
pub const DEFAULT_ADDRESS: &str = "127.0.0.1:8765";

/// The running server and the context its channels belong to.
pub struct LiveServer {
    context: Arc<Context>,
    handle: WebSocketServerHandle,
    address: String,
    clients_max: usize,
}

/// What the live server did, for the logger's report.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct LiveReport {
    /// The address served.
    pub address: String,
    /// The most viewers connected at once (sampled when the logger flushes).
    pub clients_max: usize,
}

/// `HOST:PORT`, checked.
pub fn parse_address(address: &str) -> Result<(String, u16), String> {
    let (host, port) = address
        .rsplit_once(':')
        .ok_or_else(|| format!("--live {address:?}: expected HOST:PORT, e.g. {DEFAULT_ADDRESS}"))?;
    let port: u16 = port.parse().map_err(|e| format!("--live {address:?}: port {port:?}: {e}"))?;
    if host.is_empty() {
        return Err(format!("--live {address:?}: no host (e.g. {DEFAULT_ADDRESS})"));
    }
    Ok((host.trim_start_matches('[').trim_end_matches(']').to_string(), port))
}

impl LiveServer {
    /// Starts the server on `HOST:PORT`.
    pub fn start(address: &str) -> Result<Self, String> {
        let (host, port) = parse_address(address)?;
        let context = Context::new();
        let handle = WebSocketServer::new()
            .name("hrp4-stack")
            .bind(host, port)
            .context(&context)
            .start_blocking()
            .map_err(|e| format!("--live {address}: cannot serve: {e}"))?;
        Ok(Self { context, handle, address: address.to_string(), clients_max: 0 })
    }

    /// A channel of the live view, declared as the log's channel of the same topic.
    pub fn channel(&self, topic: &str, schema: &ChannelSchema) -> Result<Arc<RawChannel>, String> {
        self.context
            .channel_builder(topic)
            .message_encoding(schema.message_encoding.as_str())
            .schema(Schema::new(schema.name.as_str(), schema.encoding.as_str(), schema.data.clone()))
            .build_raw()
            .map_err(|e| format!("live channel {topic}: {e}"))
    }

    /// Counts the viewers connected now.
    pub fn see_clients(&mut self) {
        self.clients_max = self.clients_max.max(self.handle.client_count());
    }

    /// Stops the server (its viewers are disconnected) and reports.
    pub fn stop(mut self) -> LiveReport {
        self.see_clients();
        self.handle.stop().wait_blocking();
        LiveReport { address: self.address, clients_max: self.clients_max }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_are_host_and_port() {
        assert_eq!(parse_address("127.0.0.1:8765").unwrap(), ("127.0.0.1".to_string(), 8765));
        assert_eq!(parse_address("[::1]:9000").unwrap(), ("::1".to_string(), 9000));
        assert!(parse_address("8765").unwrap_err().contains("expected HOST:PORT"));
        assert!(parse_address("localhost:99999").unwrap_err().contains("port \"99999\""));
        assert!(parse_address(":8765").unwrap_err().contains("no host"));
    }
}
