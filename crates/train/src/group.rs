//! A process group for data-parallel training: `nodes` processes (on one machine or several)
//! that each take a share of every global batch, and meet over TCP to all-reduce gradients
//! and all-gather the objective's batch-wide statistics.
//!
//! Why not burn-collective: it has no release for burn 0.22 (its newest, 0.21.0, needs
//! burn-backend 0.21), and its multi-node all-reduce hangs on the second call in every
//! strategy (tracel-ai/burn#4549, open; reproduced on loopback with 0.21.0). This module is
//! the smallest stand-in: host buffers only, behind [`Group`]'s four operations, so the
//! trainer does not change when a fixed burn-collective can take its place.
//!
//! Topology: rank 0 listens on the coordinator address; every other rank connects there and
//! says who it is; rank 0 checks the group (ranks, size, byte order) and sends each rank the
//! table of ring listeners; each rank then connects to rank `r + 1` and accepts rank `r − 1`.
//! The collectives run on that ring (the bandwidth-optimal all-reduce: reduce-scatter then
//! all-gather, each rank sending `2 (n − 1) / n` of the buffer). A peer that dies closes its
//! sockets, so its neighbours fail at once, and theirs in turn; a peer that stops answering
//! fails its neighbours after the timeout.

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream, ToSocketAddrs};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// How a process joins its group.
#[derive(Debug, Clone)]
pub struct GroupOptions {
    /// Processes in the group.
    pub nodes: usize,
    /// This process's rank, `0..nodes`; rank 0 writes the run folder.
    pub rank: usize,
    /// `HOST:PORT` where rank 0 listens and the others connect.
    pub coordinator: String,
    /// How long a collective waits for a peer before giving up, and how long joining waits
    /// for the whole group.
    pub timeout: Duration,
}

/// What went wrong in the group; names the peer.
#[derive(Debug, Clone, thiserror::Error)]
pub enum GroupError {
    #[error("bad group setting: {0}")]
    Setting(String),
    #[error("cannot join the group at {coordinator}: {reason}")]
    Join { coordinator: String, reason: String },
    #[error(
        "rank {peer} left the group ({reason}); this process stops too: see rank {peer}'s \
         output, then restart every process with --resume"
    )]
    PeerLost { peer: usize, reason: String },
    #[error("rank {peer} sent no word in {seconds} s (--group-timeout-s); this process stops")]
    Timeout { peer: usize, seconds: u64 },
    #[error("the group disagrees: {0}")]
    Mismatch(String),
}

/// Seconds and bytes spent in collectives (the waiting for slower peers included).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CommStats {
    pub seconds: f64,
    pub bytes_sent: u64,
    pub calls: u64,
}

/// A joined group. Collectives must be called by every rank in the same order with buffers
/// of the same length (all-reduce) or any length (all-gather).
pub struct Group {
    rank: usize,
    nodes: usize,
    timeout: Duration,
    ring: Option<Mutex<Ring>>,
    stats: Mutex<CommStats>,
    /// The first failure: every later collective returns it at once.
    failure: Mutex<Option<GroupError>>,
}

struct Ring {
    next: TcpStream,
    prev: TcpStream,
}

const MAGIC: &[u8; 8] = b"monobaG1";
const JOIN_POLL: Duration = Duration::from_millis(20);

impl Group {
    /// A group of one: every collective returns its input.
    pub fn single() -> Self {
        Self {
            rank: 0,
            nodes: 1,
            timeout: Duration::from_secs(600),
            ring: None,
            stats: Mutex::new(CommStats::default()),
            failure: Mutex::new(None),
        }
    }

    /// Joins the group described by `options`, waiting up to its timeout for every rank.
    pub fn join(options: &GroupOptions) -> Result<Self, GroupError> {
        let GroupOptions {
            nodes,
            rank,
            ref coordinator,
            timeout,
        } = *options;
        if nodes == 0 {
            return Err(GroupError::Setting(
                "--nodes 0: a group has at least one process".into(),
            ));
        }
        if rank >= nodes {
            return Err(GroupError::Setting(format!(
                "--node-rank {rank} with --nodes {nodes}: ranks are 0 to {}",
                nodes - 1
            )));
        }
        if timeout.is_zero() {
            return Err(GroupError::Setting("--group-timeout-s 0".into()));
        }
        if nodes == 1 {
            return Ok(Self::single());
        }
        let join_err = |reason: String| GroupError::Join {
            coordinator: coordinator.clone(),
            reason,
        };
        let address = coordinator
            .to_socket_addrs()
            .map_err(|e| join_err(format!("not a HOST:PORT address ({e})")))?
            .next()
            .ok_or_else(|| join_err("the host has no address".into()))?;
        let deadline = Instant::now() + timeout;
        let ring = if rank == 0 {
            Self::lead(address, nodes, deadline, timeout).map_err(join_err)?
        } else {
            Self::follow(address, rank, nodes, deadline, timeout).map_err(join_err)?
        };
        Ok(Self {
            rank,
            nodes,
            timeout,
            ring: Some(Mutex::new(ring)),
            stats: Mutex::new(CommStats::default()),
            failure: Mutex::new(None),
        })
    }

    /// Rank 0: accepts every other rank, checks them, sends the ring table, joins the ring.
    fn lead(
        address: SocketAddr,
        nodes: usize,
        deadline: Instant,
        timeout: Duration,
    ) -> Result<Ring, String> {
        let listener = TcpListener::bind(address).map_err(|e| format!("cannot listen: {e}"))?;
        let ring_listener = ring_listener(address.ip())?;
        let mut members: Vec<Option<(TcpStream, SocketAddr)>> = (0..nodes).map(|_| None).collect();
        let mut waiting = nodes - 1;
        while waiting > 0 {
            let (mut stream, peer) = accept_until(&listener, deadline)
                .map_err(|e| format!("{e} ({waiting} of {} ranks still missing)", nodes - 1))?;
            stream.set_nodelay(true).ok();
            set_timeouts(&stream, timeout)?;
            let hello = read_frame(&mut stream).map_err(|e| format!("from {peer}: {e}"))?;
            let (their_rank, their_nodes, port) =
                parse_hello(&hello).map_err(|e| format!("from {peer}: {e}"))?;
            let refuse = if their_nodes != nodes {
                Some(format!(
                    "{peer} says the group has {their_nodes} processes, rank 0 says {nodes}"
                ))
            } else if their_rank == 0 || their_rank >= nodes {
                Some(format!("{peer} claims rank {their_rank} of {nodes}"))
            } else if members[their_rank].is_some() {
                Some(format!("two processes claim rank {their_rank}"))
            } else {
                None
            };
            if let Some(reason) = refuse {
                let _ = write_frame(&mut stream, format!("refused: {reason}").as_bytes());
                return Err(reason);
            }
            members[their_rank] = Some((stream, SocketAddr::new(peer.ip(), port)));
            waiting -= 1;
        }
        let mut table = vec![SocketAddr::new(address.ip(), local_port(&ring_listener)?)];
        table.extend(
            members
                .iter()
                .skip(1)
                .map(|m| m.as_ref().expect("all joined").1),
        );
        let text: Vec<String> = table.iter().map(|a| a.to_string()).collect();
        let text = format!("table {}", text.join(" "));
        for (stream, _) in members.iter_mut().skip(1).flatten() {
            write_frame(stream, text.as_bytes()).map_err(|e| format!("sending the table: {e}"))?;
        }
        connect_ring(0, &table, &ring_listener, deadline, timeout)
    }

    /// Rank > 0: connects to rank 0 (retrying until it listens), says who it is, receives
    /// the ring table, joins the ring.
    fn follow(
        address: SocketAddr,
        rank: usize,
        nodes: usize,
        deadline: Instant,
        timeout: Duration,
    ) -> Result<Ring, String> {
        let local_ip = match address.ip().is_loopback() {
            true => address.ip(),
            false => std::net::IpAddr::V4(std::net::Ipv4Addr::UNSPECIFIED),
        };
        let ring_listener = ring_listener(local_ip)?;
        let mut stream = connect_until(address, deadline)?;
        set_timeouts(&stream, timeout)?;
        let hello = hello(rank, nodes, local_port(&ring_listener)?);
        write_frame(&mut stream, &hello).map_err(|e| format!("saying hello: {e}"))?;
        let reply = read_frame(&mut stream).map_err(|e| format!("waiting for the table: {e}"))?;
        let reply = String::from_utf8_lossy(&reply).into_owned();
        let Some(table) = reply.strip_prefix("table ") else {
            return Err(format!("rank 0 {reply}"));
        };
        let table: Vec<SocketAddr> = table
            .split(' ')
            .map(|a| {
                a.parse()
                    .map_err(|_| format!("rank 0 sent a bad address `{a}`"))
            })
            .collect::<Result<_, _>>()?;
        if table.len() != nodes {
            return Err(format!(
                "rank 0 sent {} addresses for {nodes} ranks",
                table.len()
            ));
        }
        connect_ring(rank, &table, &ring_listener, deadline, timeout)
    }

    pub fn rank(&self) -> usize {
        self.rank
    }
    pub fn nodes(&self) -> usize {
        self.nodes
    }
    /// Whether this process writes the run folder (rank 0).
    pub fn is_leader(&self) -> bool {
        self.rank == 0
    }
    pub fn stats(&self) -> CommStats {
        *self.stats.lock().unwrap_or_else(|p| p.into_inner())
    }
    /// The first failure of a collective, if any.
    pub fn failure(&self) -> Option<GroupError> {
        self.failure
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// Sums `buffer` element-wise over the ranks, in place; every rank ends with the same bits.
    pub fn all_reduce_sum(&self, buffer: &mut [f32]) -> Result<(), GroupError> {
        self.collective(|ring, stats| ring_all_reduce(ring, self.rank, self.nodes, buffer, stats))
    }

    /// Every rank's `bytes`, in rank order.
    pub fn all_gather(&self, bytes: Vec<u8>) -> Result<Vec<Vec<u8>>, GroupError> {
        let (mut mine, mut out) = (Some(bytes), None);
        self.collective(|ring, stats| {
            let mine = mine.take().expect("a collective runs its operation once");
            out = Some(ring_all_gather(ring, self.rank, self.nodes, mine, stats)?);
            Ok(())
        })?;
        // A group of one ran nothing: its own bytes are all there is.
        Ok(out.unwrap_or_else(|| vec![mine.expect("not taken by a group of one")]))
    }

    /// Every rank's `values`, concatenated in rank order.
    pub fn all_gather_f64(&self, values: &[f64]) -> Result<Vec<f64>, GroupError> {
        let bytes = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let all = self.all_gather(bytes)?;
        let mut out = Vec::new();
        for (peer, b) in all.iter().enumerate() {
            if b.len() % 8 != 0 {
                return Err(GroupError::Mismatch(format!(
                    "rank {peer} sent {} bytes, not whole numbers",
                    b.len()
                )));
            }
            out.extend(
                b.chunks_exact(8)
                    .map(|c| f64::from_le_bytes(c.try_into().unwrap())),
            );
        }
        Ok(out)
    }

    /// Rank 0's `values` on every rank (each rank passes its own; only rank 0's count).
    pub fn leader_values(&self, values: &[f64]) -> Result<Vec<f64>, GroupError> {
        let all = self.all_gather_f64(values)?;
        Ok(all[..values.len()].to_vec())
    }

    /// Runs one collective on the ring: the first failure is kept and returned from then on;
    /// a group of one does nothing.
    fn collective(
        &self,
        op: impl FnOnce(&mut Ring, &mut CommStats) -> Result<(), Failure>,
    ) -> Result<(), GroupError> {
        if let Some(f) = self.failure() {
            return Err(f);
        }
        let Some(ring) = &self.ring else {
            return Ok(());
        };
        let t0 = Instant::now();
        let mut ring = ring.lock().unwrap_or_else(|p| p.into_inner());
        let mut stats = CommStats::default();
        let result = op(&mut ring, &mut stats);
        let mut total = self.stats.lock().unwrap_or_else(|p| p.into_inner());
        total.seconds += t0.elapsed().as_secs_f64();
        total.bytes_sent += stats.bytes_sent;
        total.calls += 1;
        result.map_err(|f| {
            let error = f.into_error(self.rank, self.nodes, self.timeout);
            *self.failure.lock().unwrap_or_else(|p| p.into_inner()) = Some(error.clone());
            error
        })
    }
}

/// A collective's failure: on the link to the next rank or from the previous one.
enum Failure {
    Next(std::io::Error),
    Prev(std::io::Error),
    Mismatch(String),
}

impl Failure {
    fn into_error(self, rank: usize, nodes: usize, timeout: Duration) -> GroupError {
        let (peer, e) = match self {
            Failure::Next(e) => ((rank + 1) % nodes, e),
            Failure::Prev(e) => ((rank + nodes - 1) % nodes, e),
            Failure::Mismatch(m) => return GroupError::Mismatch(m),
        };
        match e.kind() {
            ErrorKind::WouldBlock | ErrorKind::TimedOut => GroupError::Timeout {
                peer,
                seconds: timeout.as_secs(),
            },
            ErrorKind::UnexpectedEof => GroupError::PeerLost {
                peer,
                reason: "it closed the connection".into(),
            },
            _ => GroupError::PeerLost {
                peer,
                reason: e.to_string(),
            },
        }
    }
}

/// Ring all-reduce of `buffer` in `nodes` chunks: reduce-scatter (after `n − 1` steps rank
/// `r` holds chunk `r + 1` summed over all ranks), then all-gather of the summed chunks. The
/// chunks go straight from and into `buffer` (received sums through one scratch chunk).
fn ring_all_reduce(
    ring: &mut Ring,
    rank: usize,
    nodes: usize,
    buffer: &mut [f32],
    stats: &mut CommStats,
) -> Result<(), Failure> {
    let len = buffer.len();
    let bounds = |c: usize| c * len / nodes..(c + 1) * len / nodes;
    let header = (len as u64).to_le_bytes();
    // The lengths first: a rank with another model would otherwise sum garbage.
    let mut theirs = [0u8; 8];
    exchange(ring, &header, &mut theirs, stats)?;
    if theirs != header {
        return Err(Failure::Mismatch(format!(
            "rank {} all-reduces {} values, rank {rank} {len}: do the processes train the \
             same model?",
            (rank + nodes - 1) % nodes,
            u64::from_le_bytes(theirs)
        )));
    }
    let mut scratch = vec![0f32; len.div_ceil(nodes)];
    for step in 0..nodes - 1 {
        let send = bounds((rank + nodes - step) % nodes);
        let recv = bounds((rank + nodes - step - 1) % nodes);
        let incoming = &mut scratch[..recv.len()];
        exchange(
            ring,
            bytemuck::cast_slice(&buffer[send]),
            bytemuck::cast_slice_mut(incoming),
            stats,
        )?;
        for (x, y) in buffer[recv].iter_mut().zip(incoming.iter()) {
            *x += *y;
        }
    }
    for step in 0..nodes - 1 {
        let send = bounds((rank + 1 + nodes - step) % nodes);
        let recv = bounds((rank + nodes - step) % nodes);
        let (out, into) = disjoint(buffer, send, recv);
        exchange(
            ring,
            bytemuck::cast_slice(out),
            bytemuck::cast_slice_mut(into),
            stats,
        )?;
    }
    Ok(())
}

/// `buffer[a]` to read and `buffer[b]` to write, for two ranges that do not overlap.
fn disjoint(
    buffer: &mut [f32],
    a: std::ops::Range<usize>,
    b: std::ops::Range<usize>,
) -> (&[f32], &mut [f32]) {
    if a.end <= b.start {
        let (low, high) = buffer.split_at_mut(b.start);
        (&low[a], &mut high[..b.len()])
    } else {
        let (low, high) = buffer.split_at_mut(a.start);
        (&high[..a.len()], &mut low[b])
    }
}

/// Ring all-gather of variable-length blocks: each step passes on the block received last,
/// its length first.
fn ring_all_gather(
    ring: &mut Ring,
    rank: usize,
    nodes: usize,
    mine: Vec<u8>,
    stats: &mut CommStats,
) -> Result<Vec<Vec<u8>>, Failure> {
    let mut blocks: Vec<Vec<u8>> = vec![Vec::new(); nodes];
    blocks[rank] = mine;
    for step in 0..nodes - 1 {
        let send = (rank + nodes - step) % nodes;
        let recv = (rank + nodes - step - 1) % nodes;
        let header = (blocks[send].len() as u64).to_le_bytes();
        blocks[recv] = exchange_with(ring, &[&header, &blocks[send]], stats, |prev| {
            let mut len = [0u8; 8];
            prev.read_exact(&mut len)?;
            let mut block = vec![0u8; u64::from_le_bytes(len) as usize];
            prev.read_exact(&mut block)?;
            Ok(block)
        })?;
    }
    Ok(blocks)
}

/// Sends `out` to the next rank while filling `into` from the previous one.
fn exchange(
    ring: &mut Ring,
    out: &[u8],
    into: &mut [u8],
    stats: &mut CommStats,
) -> Result<(), Failure> {
    exchange_with(ring, &[out], stats, |prev| prev.read_exact(into))
}

/// Sends the `out` pieces to the next rank while `receive` reads from the previous one (both
/// at once, in one round trip: with blocking sockets, ranks that all send first would fill
/// the buffers and wait on each other forever).
fn exchange_with<T>(
    ring: &mut Ring,
    out: &[&[u8]],
    stats: &mut CommStats,
    receive: impl FnOnce(&mut TcpStream) -> std::io::Result<T>,
) -> Result<T, Failure> {
    let Ring { next, prev } = ring;
    let (sent, received) = std::thread::scope(|scope| {
        let sender = scope.spawn(|| out.iter().try_for_each(|piece| next.write_all(piece)));
        let received = receive(prev);
        (
            sender.join().expect("the sending thread does not panic"),
            received,
        )
    });
    sent.map_err(Failure::Next)?;
    stats.bytes_sent += out.iter().map(|p| p.len() as u64).sum::<u64>();
    received.map_err(Failure::Prev)
}

/// A port on 127.0.0.1 that is free now, for a group on one machine (the coordinator's).
pub fn loopback_port() -> std::io::Result<u16> {
    Ok(TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

fn hello(rank: usize, nodes: usize, port: u16) -> Vec<u8> {
    let mut h = MAGIC.to_vec();
    h.extend_from_slice(&1u32.to_ne_bytes());
    h.extend_from_slice(&(rank as u32).to_le_bytes());
    h.extend_from_slice(&(nodes as u32).to_le_bytes());
    h.extend_from_slice(&port.to_le_bytes());
    h
}

fn parse_hello(h: &[u8]) -> Result<(usize, usize, u16), String> {
    if h.len() != 22 || &h[..8] != MAGIC {
        return Err("not a monoba training process (or another version)".into());
    }
    // Buffers travel as host floats: the group must share a byte order.
    if h[8..12] != 1u32.to_ne_bytes() {
        return Err("a machine of the other byte order".into());
    }
    let word = |i: usize| u32::from_le_bytes(h[i..i + 4].try_into().unwrap()) as usize;
    Ok((word(12), word(16), u16::from_le_bytes([h[20], h[21]])))
}

fn write_frame(stream: &mut TcpStream, bytes: &[u8]) -> std::io::Result<()> {
    stream.write_all(&(bytes.len() as u64).to_le_bytes())?;
    stream.write_all(bytes)
}

/// A setup message: at most 64 KiB (it is a hello or a table).
fn read_frame(stream: &mut TcpStream) -> std::io::Result<Vec<u8>> {
    let mut len = [0u8; 8];
    stream.read_exact(&mut len)?;
    let len = u64::from_le_bytes(len);
    if len > 1 << 16 {
        return Err(std::io::Error::new(
            ErrorKind::InvalidData,
            format!("a setup message of {len} bytes: not a monoba training process"),
        ));
    }
    let mut bytes = vec![0u8; len as usize];
    stream.read_exact(&mut bytes)?;
    Ok(bytes)
}

fn set_timeouts(stream: &TcpStream, timeout: Duration) -> Result<(), String> {
    stream
        .set_read_timeout(Some(timeout))
        .and_then(|_| stream.set_write_timeout(Some(timeout)))
        .map_err(|e| format!("cannot set the socket timeout: {e}"))
}

fn ring_listener(ip: std::net::IpAddr) -> Result<TcpListener, String> {
    TcpListener::bind(SocketAddr::new(ip, 0))
        .map_err(|e| format!("cannot listen for the ring: {e}"))
}

fn local_port(listener: &TcpListener) -> Result<u16, String> {
    listener
        .local_addr()
        .map(|a| a.port())
        .map_err(|e| format!("cannot read the ring port: {e}"))
}

fn accept_until(
    listener: &TcpListener,
    deadline: Instant,
) -> Result<(TcpStream, SocketAddr), String> {
    listener
        .set_nonblocking(true)
        .map_err(|e| format!("cannot poll the listener: {e}"))?;
    loop {
        match listener.accept() {
            Ok((stream, peer)) => {
                stream
                    .set_nonblocking(false)
                    .map_err(|e| format!("cannot use the connection from {peer}: {e}"))?;
                return Ok((stream, peer));
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                if Instant::now() >= deadline {
                    return Err("timed out waiting for the other processes".into());
                }
                std::thread::sleep(JOIN_POLL);
            }
            Err(e) => return Err(format!("accepting a connection: {e}")),
        }
    }
}

fn connect_until(address: SocketAddr, deadline: Instant) -> Result<TcpStream, String> {
    loop {
        match TcpStream::connect_timeout(&address, Duration::from_secs(1)) {
            Ok(s) => {
                s.set_nodelay(true).ok();
                return Ok(s);
            }
            Err(e) => {
                if Instant::now() >= deadline {
                    return Err(format!("no process listens there ({e})"));
                }
                std::thread::sleep(JOIN_POLL);
            }
        }
    }
}

/// Connects to rank `rank + 1`'s ring listener and accepts rank `rank − 1` on ours.
fn connect_ring(
    rank: usize,
    table: &[SocketAddr],
    listener: &TcpListener,
    deadline: Instant,
    timeout: Duration,
) -> Result<Ring, String> {
    let nodes = table.len();
    let next_rank = (rank + 1) % nodes;
    let prev_rank = (rank + nodes - 1) % nodes;
    let mut next = connect_until(table[next_rank], deadline)
        .map_err(|e| format!("rank {next_rank} at {}: {e}", table[next_rank]))?;
    set_timeouts(&next, timeout)?;
    write_frame(&mut next, &(rank as u32).to_le_bytes()).map_err(|e| e.to_string())?;
    let (mut prev, peer) = accept_until(listener, deadline)
        .map_err(|e| format!("rank {prev_rank} never connected to the ring: {e}"))?;
    prev.set_nodelay(true).ok();
    set_timeouts(&prev, timeout)?;
    let who = read_frame(&mut prev).map_err(|e| format!("from {peer}: {e}"))?;
    if who != (prev_rank as u32).to_le_bytes() {
        return Err(format!("{peer} joined the ring, not rank {prev_rank}"));
    }
    Ok(Ring { next, prev })
}

/// The objective's batch-wide statistics through the group; a failed gather gives this
/// process's own values (the objective stays well-formed) and the step then reports the
/// failure ([`Group::failure`]).
impl monoba_core::ProcessShare for Group {
    fn gather(&self, values: Vec<f64>) -> Vec<f64> {
        self.all_gather_f64(&values).unwrap_or(values)
    }
}

/// Sums `grads` over the group in place: one buffer of every parameter's gradient, in the
/// model's parameter order, all-reduced at once. A parameter without a gradient counts as
/// zeros; it must lack one on every rank or on none.
pub fn all_reduce_gradients(
    group: &Group,
    model: &monoba_core::MonobaModel,
    grads: &mut burn::optim::GradientsParams,
) -> Result<(), GroupError> {
    use burn::module::Module;
    let mut flat = Flatten {
        grads,
        buffer: Vec::new(),
        present: Vec::new(),
    };
    model.visit(&mut flat);
    let Flatten {
        mut buffer,
        present,
        ..
    } = flat;
    let params = present.len();
    // The presence flags ride at the end: their sums say which ranks had a gradient.
    buffer.extend(present.iter().map(|&p| f32::from(u8::from(p))));
    group.all_reduce_sum(&mut buffer)?;
    let counts: Vec<usize> = buffer[buffer.len() - params..]
        .iter()
        .map(|&c| c.round() as usize)
        .collect();
    if let Some(i) = counts.iter().position(|&c| c != 0 && c != group.nodes()) {
        return Err(GroupError::Mismatch(format!(
            "parameter {i} has a gradient on {} of {} ranks",
            counts[i],
            group.nodes()
        )));
    }
    buffer.truncate(buffer.len() - params);
    let mut unflat = Unflatten {
        grads,
        buffer: &buffer,
        at: 0,
        counts: &counts,
        index: 0,
    };
    model.visit(&mut unflat);
    Ok(())
}

/// CRC-32 of every parameter's values, in the model's order: equal on every rank while the
/// ranks' weights are equal.
pub fn weights_checksum(model: &monoba_core::MonobaModel) -> u32 {
    use burn::module::Module;
    struct Crc(crc32fast::Hasher);
    impl burn::module::ModuleVisitor for Crc {
        fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
            let values = param.val().to_data().convert::<f32>();
            self.0.update(values.as_bytes());
        }
    }
    let mut crc = Crc(crc32fast::Hasher::new());
    model.visit(&mut crc);
    crc.0.finalize()
}

/// Every parameter's values, in the model's order (to compare the weights of two runs).
pub fn parameter_values(model: &monoba_core::MonobaModel) -> Vec<Vec<f32>> {
    use burn::module::Module;
    struct Values(Vec<Vec<f32>>);
    impl burn::module::ModuleVisitor for Values {
        fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
            let data = param.val().to_data().convert::<f32>();
            self.0
                .push(data.try_to_vec::<f32>().expect("converted to f32"));
        }
    }
    let mut v = Values(Vec::new());
    model.visit(&mut v);
    v.0
}

use burn::tensor::{Tensor, TensorData};

struct Flatten<'a> {
    grads: &'a burn::optim::GradientsParams,
    buffer: Vec<f32>,
    present: Vec<bool>,
}

impl burn::module::ModuleVisitor for Flatten<'_> {
    fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
        match self.grads.get::<D>(param.id) {
            Some(g) => {
                let data = g.to_data().convert::<f32>();
                self.buffer
                    .extend_from_slice(data.as_slice::<f32>().expect("converted to f32"));
                self.present.push(true);
            }
            None => {
                let n: usize = param.shape().num_elements();
                self.buffer.extend(std::iter::repeat_n(0.0, n));
                self.present.push(false);
            }
        }
    }
}

struct Unflatten<'a> {
    grads: &'a mut burn::optim::GradientsParams,
    buffer: &'a [f32],
    at: usize,
    counts: &'a [usize],
    index: usize,
}

impl burn::module::ModuleVisitor for Unflatten<'_> {
    fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
        let shape = param.shape();
        let n = shape.num_elements();
        let values = &self.buffer[self.at..self.at + n];
        self.at += n;
        let present = self.counts[self.index] > 0;
        self.index += 1;
        if present {
            // On every rank, so here too: the reduced gradient goes where this one was.
            let device = match self.grads.remove::<D>(param.id) {
                Some(g) => g.device(),
                None => param.val().device().without_autodiff(),
            };
            let data = TensorData::new(values.to_vec(), shape);
            self.grads
                .register::<D>(param.id, Tensor::<D>::from_data(data, &device));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn options(nodes: usize, rank: usize, port: u16) -> GroupOptions {
        GroupOptions {
            nodes,
            rank,
            coordinator: format!("127.0.0.1:{port}"),
            timeout: Duration::from_secs(20),
        }
    }

    /// Runs `body` on `nodes` threads, each a rank of a loopback group.
    fn on_group<T: Send>(nodes: usize, body: impl Fn(&Group) -> T + Sync) -> Vec<T> {
        let port = loopback_port().unwrap();
        std::thread::scope(|s| {
            let handles: Vec<_> = (0..nodes)
                .map(|rank| {
                    let body = &body;
                    s.spawn(move || body(&Group::join(&options(nodes, rank, port)).unwrap()))
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        })
    }

    #[test]
    fn all_reduce_sums_every_element_and_all_gather_keeps_rank_order() {
        for nodes in [2, 3, 4] {
            // Lengths below, at and above the chunk count, and uneven chunks.
            for len in [1usize, 3, 7, 1000] {
                let results = on_group(nodes, |g| {
                    let mut v: Vec<f32> =
                        (0..len).map(|i| (i * 10 + g.rank() + 1) as f32).collect();
                    g.all_reduce_sum(&mut v).unwrap();
                    let gathered = g
                        .all_gather_f64(&vec![g.rank() as f64; g.rank() + 1])
                        .unwrap();
                    let lead = g.leader_values(&[g.rank() as f64 + 0.5]).unwrap();
                    (v, gathered, lead)
                });
                let sum_ranks: usize = (1..=nodes).sum();
                let want: Vec<f32> = (0..len)
                    .map(|i| (i * 10 * nodes + sum_ranks) as f32)
                    .collect();
                let want_gather: Vec<f64> =
                    (0..nodes).flat_map(|r| vec![r as f64; r + 1]).collect();
                for (v, gathered, lead) in results {
                    assert_eq!(v, want, "nodes {nodes} len {len}");
                    assert_eq!(gathered, want_gather);
                    assert_eq!(lead, vec![0.5]);
                }
            }
        }
    }

    #[test]
    fn a_peer_that_leaves_fails_the_others_at_once_naming_it() {
        let t0 = Instant::now();
        let results = on_group(3, |g| {
            let mut v = vec![1.0f32; 10];
            g.all_reduce_sum(&mut v).unwrap();
            if g.rank() == 1 {
                return None; // drops its sockets, as a killed process's are closed
            }
            std::thread::sleep(Duration::from_millis(50));
            let mut v = vec![1.0f32; 10];
            let first = g.all_reduce_sum(&mut v).unwrap_err();
            // Later collectives fail at once with the same error.
            let again = g.all_gather(vec![1]).unwrap_err();
            Some((first.to_string(), again.to_string()))
        });
        assert!(t0.elapsed() < Duration::from_secs(10), "{:?}", t0.elapsed());
        for r in results.into_iter().flatten() {
            assert!(r.0.contains("left the group"), "{}", r.0);
            assert_eq!(r.0, r.1);
        }
    }

    #[test]
    fn a_wrong_group_is_refused_by_name() {
        let port = loopback_port().unwrap();
        let e = std::thread::scope(|s| {
            let lead = s.spawn(|| Group::join(&options(2, 0, port)).err());
            let follower = Group::join(&options(3, 1, port)).err();
            (lead.join().unwrap(), follower)
        });
        let lead = e.0.unwrap().to_string();
        assert!(lead.contains("has 3 processes, rank 0 says 2"), "{lead}");
        assert!(e.1.unwrap().to_string().contains("refused"));
        let bad = Group::join(&options(2, 2, port)).err().unwrap().to_string();
        assert!(bad.contains("--node-rank 2 with --nodes 2"), "{bad}");
        let mut zero = options(2, 1, port);
        zero.timeout = Duration::ZERO;
        let e = Group::join(&zero).err().unwrap().to_string();
        assert!(e.contains("--group-timeout-s 0"), "{e}");
        let mut bad = options(2, 1, port);
        bad.coordinator = "no-port-here".into();
        let e = Group::join(&bad).err().unwrap().to_string();
        assert!(
            e.contains("no-port-here") && e.contains("not a HOST:PORT"),
            "{e}"
        );
        let mut o = options(2, 1, port);
        o.timeout = Duration::from_millis(300);
        let alone = Group::join(&o).err().unwrap().to_string();
        assert!(alone.contains("no process listens there"), "{alone}");
    }

    #[test]
    fn all_reduce_of_different_lengths_is_refused() {
        let results = on_group(2, |g| {
            let mut v = vec![1.0f32; 4 + g.rank()];
            g.all_reduce_sum(&mut v).unwrap_err().to_string()
        });
        assert!(
            results.iter().any(|e| e.contains("same model")),
            "{results:?}"
        );
    }
}
