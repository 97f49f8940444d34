//! Reading trial files: the one reader of the format, used by replay (play, bench, resim,
//! recover), the logger's own recovery and every test.
//!
//! One record pump underneath: mcap's sans-io `LinearReader` fed from any [`Read`], records in
//! file order, memory bounded by one chunk. Three ways in:
//!
//! - [`TrialReader`]: the messages in file order, streaming, decoding only the channels of its
//!   [`Select`]ion (the others are counted, never decoded: resim asks for frames, commands and
//!   states and never pays for `/tf` or `/cmd_vel`). A chunk's messages come out only once the
//!   whole chunk is in and its CRC checked, so a file cut anywhere (a crash: no footer, an
//!   open chunk) yields exactly the messages of its whole chunks and then ends;
//!   [`TrialReader::recovery`] says how much came out and why it stopped. The metadata and
//!   attachments it passes are kept.
//! - [`TrialHead`]: the metadata and the attached configuration, which the writer puts before
//!   the first message: read from the start of the file up to the first chunk after them,
//!   which is skipped unopened, so the head of a long or unfinished file costs a few records.
//! - [`read_trial`]: a whole file decoded into a [`Trial`], on a [`TrialReader`] of every
//!   channel.
//!
//! Every message is decoded by the schema module's codec, the one the writer encodes with
//! ([`LoggedMessage::decode`]; for [`TrialReader::samples`], a payload's
//! [`Logged::decode_cdr`] straight into a [`Sample`]), so reader and writer cannot drift
//! apart.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use mcap::records::{op, Record};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use onav_bus::{DriveCommand, MocapFrame, NavState, SentCommand, TickTiming, TrialEvent};

use crate::meta::{AttachedFile, TrialMeta, TrialStart};
use crate::schema::{
    Channel, DecodeError, GoalPose, Logged, LoggedMessage, Sample, Transform, Twist,
};

/// The longest record a reader takes in, bytes: far above the largest chunk the writer makes
/// (16 MiB), and what bounds the memory a damaged length field can ask for.
pub const RECORD_LENGTH_LIMIT: usize = 64 << 20;
/// Records a head read looks at, at most, in a file whose metadata is not where the logger
/// puts it.
pub const HEAD_RECORD_LIMIT: usize = 256;
/// Read buffer of a file opened by path, bytes.
const READ_BUFFER: usize = 256 * 1024;

/// Which channels a [`TrialReader`] decodes; the others are counted, not decoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Select([bool; Channel::COUNT]);

impl Select {
    /// No channel decoded (counting only).
    pub const NONE: Select = Select([false; Channel::COUNT]);
    /// Every channel, `/cmd_vel` and `/tf` included.
    pub const ALL: Select = Select([true; Channel::COUNT]);
    /// The bus payload channels (what a copy needs: `/tf` and `/cmd_vel` derive from them).
    pub const PAYLOADS: Select = Select::of(&Channel::PAYLOADS);
    /// Mocap frames only (play).
    pub const FRAMES: Select = Select::of(&[Channel::MocapFrames]);
    /// What resim needs: frames, commands, states.
    pub const RESIM: Select = Select::of(&[
        Channel::MocapFrames,
        Channel::RobotCmd,
        Channel::ControlState,
    ]);

    /// These channels.
    pub const fn of(channels: &[Channel]) -> Select {
        let mut set = [false; Channel::COUNT];
        let mut i = 0;
        while i < channels.len() {
            set[channels[i] as usize] = true;
            i += 1;
        }
        Select(set)
    }

    /// This selection and `channel`.
    pub const fn with(mut self, channel: Channel) -> Select {
        self.0[channel as usize] = true;
        self
    }

    /// Whether `channel` is decoded.
    pub fn wants(&self, channel: Channel) -> bool {
        self.0[channel.index()]
    }
}

/// A trial file could not be read at all, or one message could not be decoded.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be opened.
    #[error("cannot read {path}: {source}")]
    Open {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Not a single record could be read (bad magic, an empty file).
    #[error("{path} is not an MCAP file: {detail}")]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// The reader's complaint.
        detail: String,
    },
    /// One message could not be decoded (the stream goes on).
    #[error("message {sequence} on {}: {source}", channel.topic())]
    Decode {
        /// Its channel.
        channel: Channel,
        /// Its MCAP sequence.
        sequence: u32,
        /// Why.
        source: DecodeError,
    },
}

/// One decoded message with its MCAP header fields.
#[derive(Clone, Debug, PartialEq)]
pub struct ReadMessage {
    /// The channel.
    pub channel: Channel,
    /// MCAP sequence (the payload seq, truncated to u32).
    pub sequence: u32,
    /// MCAP log time: the payload's publish stamp in Unix ns (CLOCK_MONOTONIC ns in files
    /// written before the logger moved log times to the wall clock: [`TrialHead::log_time_is_unix`]).
    pub log_time: u64,
    /// MCAP publish time (the same).
    pub publish_time: u64,
    /// The decoded message.
    pub message: LoggedMessage,
}

/// How much of a file a reader got out, and why it stopped.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Recovery {
    /// Messages read per channel ([`Channel::index`]), decoded or not selected (a chunk of
    /// channels none of which is selected is counted from its message indexes, unopened); not
    /// the undecodable ones.
    pub counts: [u64; Channel::COUNT],
    /// Messages on topics that are not onav channels (skipped).
    pub foreign: u64,
    /// Messages that failed to decode (skipped).
    pub undecodable: u64,
    /// The stream reached the end magic with no error (false for an unfinished file).
    pub complete: bool,
    /// What ended the stream early, if anything.
    pub error: Option<String>,
}

impl Recovery {
    /// All messages read.
    pub fn messages(&self) -> u64 {
        self.counts.iter().sum()
    }
}

/// `read N messages (file complete)`, or `read N messages of an unfinished or damaged file
/// (what ended it): recovered what its closed chunks hold`, and the undecodable count if any.
impl std::fmt::Display for Recovery {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let n = self.messages();
        match (&self.error, self.complete) {
            (_, true) => write!(f, "read {n} messages (file complete)")?,
            (None, false) => write!(f, "read {n} messages (stopped before the file's end)")?,
            (Some(e), false) => write!(
                f,
                "read {n} messages of an unfinished or damaged file ({e}): recovered what its closed chunks hold"
            )?,
        }
        if self.undecodable > 0 {
            write!(f, ", {} undecodable skipped", self.undecodable)?;
        }
        Ok(())
    }
}

/// Per-channel counts as `(topic, n)` pairs, channels with messages only.
pub fn channel_counts(counts: &[u64; Channel::COUNT]) -> Vec<(&'static str, u64)> {
    Channel::ALL
        .iter()
        .map(|c| (c.topic(), counts[c.index()]))
        .filter(|(_, n)| *n > 0)
        .collect()
}

/// Metadata records by name (`onav`, `parameters`, `onav_counts`).
pub type Metadata = BTreeMap<String, BTreeMap<String, String>>;

/// The records around the messages that a reader keeps: metadata and attachments.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
struct Kept {
    metadata: Metadata,
    attachments: Vec<AttachedFile>,
}

impl Kept {
    /// Keeps a metadata or attachment record (parsed from `opcode` and `data`); true if it was
    /// one.
    fn keep(&mut self, opcode: u8, data: &[u8]) -> Result<bool, String> {
        match mcap::parse_record(opcode, data).map_err(|e| e.to_string())? {
            Record::Metadata(m) => {
                self.metadata.insert(m.name, m.metadata);
                Ok(true)
            }
            Record::Attachment { header, data, .. } => {
                self.attachments.push(AttachedFile {
                    name: header.name,
                    media_type: header.media_type,
                    data: data.into_owned(),
                });
                Ok(true)
            }
            _ => Ok(false),
        }
    }
}

/// Records in file order out of any byte source (mcap's sans-io linear reader, fed on demand).
struct Pump<R> {
    source: R,
    reader: LinearReader,
}

impl<R: Read> Pump<R> {
    fn new(source: R, options: LinearReaderOptions) -> Pump<R> {
        Pump {
            source,
            reader: LinearReader::new_with_options(
                options.with_record_length_limit(RECORD_LENGTH_LIMIT),
            ),
        }
    }

    /// Hands the next record (opcode, body) to `take`; None at the end of the file, the
    /// reader's or the source's error as text when the file breaks off.
    fn next_record<T>(&mut self, take: impl FnOnce(u8, &[u8]) -> T) -> Option<Result<T, String>> {
        loop {
            match self.reader.next_event()? {
                Err(e) => return Some(Err(e.to_string())),
                Ok(LinearReadEvent::Record { opcode, data }) => {
                    return Some(Ok(take(opcode, data)))
                }
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let read = loop {
                        match self.source.read(self.reader.insert(need)) {
                            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                            other => break other,
                        }
                    };
                    match read {
                        Ok(n) => self.reader.notify_read(n),
                        Err(e) => return Some(Err(format!("read error: {e}"))),
                    }
                }
            }
        }
    }
}

/// What a [`TrialReader`] knows besides its position: the channel table, the counts, and the
/// records it keeps.
struct Seen {
    select: Select,
    /// MCAP channel id -> onav channel (None: a foreign topic).
    channels: Vec<Option<Channel>>,
    recovery: Recovery,
    records: u64,
    kept: Kept,
}

/// A message of a selected channel, not yet decoded: its channel, header and CDR data.
struct Selected<'a> {
    channel: Channel,
    header: mcap::records::MessageHeader,
    data: &'a [u8],
}

impl Seen {
    /// Notes one record (channels, metadata, attachments, counts) and hands back the message
    /// it is if its channel is selected. Err: a record that does not parse.
    fn select<'a>(&mut self, opcode: u8, data: &'a [u8]) -> Result<Option<Selected<'a>>, String> {
        self.records += 1;
        match opcode {
            op::MESSAGE => {}
            op::CHANNEL => {
                if let Record::Channel(c) =
                    mcap::parse_record(opcode, data).map_err(|e| e.to_string())?
                {
                    let id = usize::from(c.id);
                    if self.channels.len() <= id {
                        self.channels.resize(id + 1, None);
                    }
                    self.channels[id] = Channel::from_topic(&c.topic);
                }
                return Ok(None);
            }
            op::METADATA | op::ATTACHMENT => {
                self.kept.keep(opcode, data)?;
                return Ok(None);
            }
            _ => return Ok(None),
        }
        // A message parsed from a borrowed body borrows its data from it.
        let Record::Message {
            header,
            data: Cow::Borrowed(data),
        } = mcap::parse_record(opcode, data).map_err(|e| e.to_string())?
        else {
            return Ok(None);
        };
        let Some(channel) = self
            .channels
            .get(usize::from(header.channel_id))
            .copied()
            .flatten()
        else {
            self.recovery.foreign += 1;
            return Ok(None);
        };
        if !self.select.wants(channel) {
            self.recovery.counts[channel.index()] += 1;
            return Ok(None);
        }
        Ok(Some(Selected {
            channel,
            header,
            data,
        }))
    }

    /// Counts a message decoded or not.
    fn decoded<T>(
        &mut self,
        m: &Selected<'_>,
        decoded: Result<T, DecodeError>,
    ) -> Result<T, ReadError> {
        match decoded {
            Ok(t) => {
                self.recovery.counts[m.channel.index()] += 1;
                Ok(t)
            }
            Err(source) => {
                self.recovery.undecodable += 1;
                Err(ReadError::Decode {
                    channel: m.channel,
                    sequence: m.header.sequence,
                    source,
                })
            }
        }
    }

    /// A message of a selected channel, decoded into `out` (or its decode error).
    fn message(&mut self, m: &Selected<'_>, out: &mut Option<Result<ReadMessage, ReadError>>) {
        let decoded = LoggedMessage::decode(m.channel, m.data).map(|message| ReadMessage {
            channel: m.channel,
            sequence: m.header.sequence,
            log_time: m.header.log_time,
            publish_time: m.header.publish_time,
            message,
        });
        *out = Some(self.decoded(m, decoded));
    }

    /// A bus payload of a selected channel, decoded straight into a [`Sample`] in `out` (a
    /// frame is 3 KB: no detour through [`ReadMessage`]); one that does not decode is counted
    /// undecodable and skipped, `/tf` and `/cmd_vel` are counted and skipped.
    fn sample(&mut self, m: &Selected<'_>, out: &mut Option<Sample>) {
        match m.channel {
            Channel::MocapFrames => self.put(m, MocapFrame::decode_cdr(m.data), Sample::Mocap, out),
            Channel::RobotCmd => self.put(m, DriveCommand::decode_cdr(m.data), Sample::Cmd, out),
            Channel::ControlState => self.put(m, NavState::decode_cdr(m.data), Sample::State, out),
            Channel::ControlTiming => {
                self.put(m, TickTiming::decode_cdr(m.data), Sample::Timing, out)
            }
            Channel::TrialEvents => self.put(m, TrialEvent::decode_cdr(m.data), Sample::Event, out),
            Channel::RobotSent => self.put(m, SentCommand::decode_cdr(m.data), Sample::Sent, out),
            Channel::CmdVel | Channel::Tf | Channel::Goal => {
                self.recovery.counts[m.channel.index()] += 1
            }
        }
    }

    /// Puts a decoded payload in `out` as a [`Sample`], counted, or counts it undecodable.
    /// (Inlined so that a 3 KB frame is copied once, into `out`: resim reads about a thousand
    /// frames per second of trial.)
    #[inline(always)]
    fn put<M>(
        &mut self,
        m: &Selected<'_>,
        decoded: Result<M, DecodeError>,
        wrap: fn(M) -> Sample,
        out: &mut Option<Sample>,
    ) {
        match decoded {
            Ok(payload) => {
                self.recovery.counts[m.channel.index()] += 1;
                *out = Some(wrap(payload));
            }
            Err(_) => self.recovery.undecodable += 1,
        }
    }
}

/// The messages of a trial file in file order, decoded for the selected channels (see the
/// [module docs](self)). A message that fails to decode comes out as an error and the stream
/// goes on; a file that breaks off ends the stream, and [`TrialReader::recovery`] says why.
pub struct TrialReader<R: Read> {
    /// The file's records (None while another thread reads ahead: [`TrialReader::read_ahead`]).
    pump: Option<Pump<R>>,
    seen: Seen,
    chunks: Chunks,
    done: bool,
    ahead: Option<Ahead>,
}

/// Selected messages handed over by the read-ahead thread in one go: their channels, headers
/// and CDR data, copied out of their chunks.
#[derive(Default)]
struct Batch {
    data: Vec<u8>,
    messages: Vec<(
        Channel,
        mcap::records::MessageHeader,
        std::ops::Range<usize>,
    )>,
}

/// Messages per [`Batch`].
const BATCH_MESSAGES: usize = 256;
/// Batches the read-ahead thread may be ahead by.
const BATCHES_AHEAD: usize = 4;

impl Batch {
    /// An empty batch with room for a batch of frames.
    fn with_room() -> Batch {
        Batch {
            data: Vec::with_capacity(BATCH_MESSAGES * 512),
            messages: Vec::with_capacity(BATCH_MESSAGES),
        }
    }

    fn push(&mut self, m: &Selected<'_>) {
        let at = self.data.len();
        self.data.extend_from_slice(m.data);
        self.messages
            .push((m.channel, m.header, at..self.data.len()));
    }

    fn clear(&mut self) {
        self.data.clear();
        self.messages.clear();
    }
}

/// What the read-ahead thread sends.
enum AheadItem {
    Batch(Batch),
    /// The stream ended: the thread's own bookkeeping (what it counted unselected, the
    /// metadata, why it stopped) and its chunks skipped and opened.
    Done(Box<(Seen, u64, u64)>),
}

/// The main thread's end of a read-ahead.
struct Ahead {
    rx: crossbeam_channel::Receiver<AheadItem>,
    /// Batches read out, handed back for reuse.
    back: crossbeam_channel::Sender<Batch>,
    batch: Batch,
    at: usize,
}

/// Chunks as the outer pump hands them over, whole and unopened: each waits until its message
/// indexes (which follow it) tell which channels it holds; one that holds none of the selected
/// channels is counted from its indexes and never decompressed, any other is opened and its
/// records read from an inner pump over its bytes.
#[derive(Default)]
struct Chunks {
    /// The waiting chunk record (opcode, length, body), if `waiting`.
    bytes: Vec<u8>,
    waiting: bool,
    /// Its message indexes so far: messages per channel, and whether any names a channel
    /// that is selected or not an onav channel.
    counts: [u64; Channel::COUNT],
    indexed: bool,
    wanted: bool,
    /// The reader of opened chunks: one for the whole file (its decompressors are reused),
    /// fed one chunk record at a time; `open` while it holds a chunk not yet read out.
    inner: Option<LinearReader>,
    open: bool,
    /// How much of `bytes` the inner reader has taken.
    fed: usize,
    /// What the outer pump gave after the waiting chunk, kept while the chunk is read.
    stash: Option<Stashed>,
    stash_bytes: Vec<u8>,
    /// Chunks skipped unopened, and opened.
    skipped: u64,
    opened: u64,
}

/// An outer record (or the outer stream's end) put aside while an opened chunk is read.
enum Stashed {
    /// A record: its opcode (its body is in [`Chunks::stash_bytes`]).
    Record(u8),
    /// The end of the outer stream: clean (None) or the error that ended it.
    End(Option<String>),
}

impl Chunks {
    /// Keeps a chunk record's body as the waiting chunk.
    fn wait(&mut self, body: &[u8]) {
        self.bytes.clear();
        self.bytes.push(op::CHUNK);
        self.bytes
            .extend_from_slice(&(body.len() as u64).to_le_bytes());
        self.bytes.extend_from_slice(body);
        self.waiting = true;
        self.counts = [0; Channel::COUNT];
        self.indexed = false;
        self.wanted = false;
    }

    /// Notes one message index of the waiting chunk.
    fn index(&mut self, seen: &Seen, body: &[u8]) -> Result<(), String> {
        if let Record::MessageIndex(index) =
            mcap::parse_record(op::MESSAGE_INDEX, body).map_err(|e| e.to_string())?
        {
            self.indexed = true;
            match seen
                .channels
                .get(usize::from(index.channel_id))
                .copied()
                .flatten()
            {
                Some(channel) if !seen.select.wants(channel) => {
                    self.counts[channel.index()] += index.records.len() as u64;
                }
                _ => self.wanted = true,
            }
        }
        Ok(())
    }

    /// Decides the waiting chunk (its indexes are all in, or the stream ended after it):
    /// opens it (true) or counts it unopened (false). `force` opens it whatever its indexes
    /// say (the stream ended: some may be missing).
    fn decide(&mut self, seen: &mut Seen, force: bool) -> bool {
        self.waiting = false;
        if force || !self.indexed || self.wanted {
            self.opened += 1;
            self.open = true;
            self.fed = 0;
            true
        } else {
            self.skipped += 1;
            for (total, n) in seen.recovery.counts.iter_mut().zip(self.counts) {
                *total += n;
            }
            false
        }
    }

    /// Puts an outer record aside until the opened chunk is read.
    fn stash(&mut self, opcode: u8, body: &[u8]) {
        self.stash_bytes.clear();
        self.stash_bytes.extend_from_slice(body);
        self.stash = Some(Stashed::Record(opcode));
    }

    /// Hands the next record of the opened chunk to `take`; None once the chunk is read out
    /// (the inner reader then waits, between records, for the next chunk).
    fn next_record<T>(&mut self, take: impl FnOnce(u8, &[u8]) -> T) -> Option<Result<T, String>> {
        let reader = self.inner.get_or_insert_with(|| {
            LinearReader::new_with_options(
                LinearReaderOptions::default()
                    .with_skip_start_magic(true)
                    .with_skip_end_magic(true)
                    .with_prevalidate_chunk_crcs(true)
                    .with_record_length_limit(RECORD_LENGTH_LIMIT),
            )
        });
        loop {
            match reader.next_event()? {
                Err(e) => return Some(Err(e.to_string())),
                Ok(LinearReadEvent::Record { opcode, data }) => {
                    return Some(Ok(take(opcode, data)))
                }
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let left = &self.bytes[self.fed..];
                    if left.is_empty() {
                        self.open = false;
                        return None;
                    }
                    let n = need.min(left.len());
                    reader.insert(n).copy_from_slice(&left[..n]);
                    reader.notify_read(n);
                    self.fed += n;
                }
            }
        }
    }
}

impl TrialReader<BufReader<File>> {
    /// Opens a trial file.
    pub fn open(path: &Path, select: Select) -> Result<Self, ReadError> {
        let file = File::open(path).map_err(|source| ReadError::Open {
            path: path.to_owned(),
            source,
        })?;
        Ok(TrialReader::new(
            BufReader::with_capacity(READ_BUFFER, file),
            select,
        ))
    }
}

impl<R: Read> TrialReader<R> {
    /// Streams from any byte source.
    pub fn new(source: R, select: Select) -> Self {
        TrialReader {
            // Chunks come out of the file whole and unopened (a chunk cut short never comes
            // out); an opened one is decompressed whole and its CRC checked before its first
            // message comes out, so a chunk yields all its messages or none.
            pump: Some(Pump::new(
                source,
                LinearReaderOptions::default().with_emit_chunks(true),
            )),
            chunks: Chunks::default(),
            seen: Seen {
                select,
                channels: Vec::new(),
                recovery: Recovery::default(),
                records: 0,
                kept: Kept::default(),
            },
            done: false,
            ahead: None,
        }
    }

    /// Messages read so far per channel, whether the stream reached the file's end magic, and
    /// what ended it early. Final once the iterator returned `None`.
    pub fn recovery(&self) -> &Recovery {
        &self.seen.recovery
    }

    /// The metadata records passed so far (`onav` and `parameters` near the start,
    /// `onav_counts` at the end of a finished file).
    pub fn metadata(&self) -> &Metadata {
        &self.seen.kept.metadata
    }

    /// The attachments passed so far (the configuration, near the start).
    pub fn attachments(&self) -> &[AttachedFile] {
        &self.seen.kept.attachments
    }

    /// The bus payloads of the stream, in file order (undecodable messages skipped, counted in
    /// [`Recovery::undecodable`]; `/tf` and `/cmd_vel` skipped).
    pub fn samples(&mut self) -> Samples<'_, R> {
        Samples(self)
    }
}

impl<R: Read + Send + 'static> TrialReader<R> {
    /// The same stream, read ahead by a thread of its own: it reads the file, opens (and
    /// decompresses) the chunks that hold selected channels and hands their selected messages
    /// over in batches, while this thread decodes them and the caller uses them (resim runs
    /// its ticks meanwhile). The messages, their order, the counts and the end are the same
    /// as reading in this thread; the metadata and attachments are known once the stream has
    /// ended.
    pub fn read_ahead(mut self) -> Self {
        let Some(pump) = self.pump.take() else {
            return self;
        };
        let mut worker = TrialReader {
            pump: Some(pump),
            seen: Seen {
                select: self.seen.select,
                channels: Vec::new(),
                recovery: Recovery::default(),
                records: 0,
                kept: Kept::default(),
            },
            chunks: Chunks::default(),
            done: self.done,
            ahead: None,
        };
        let (tx, rx) = crossbeam_channel::bounded(BATCHES_AHEAD);
        let (back, returned) = crossbeam_channel::bounded::<Batch>(BATCHES_AHEAD + 2);
        let spawned = std::thread::Builder::new()
            .name("onav-read-ahead".to_owned())
            .spawn(move || loop {
                let mut batch = returned.try_recv().unwrap_or_else(|_| Batch::with_room());
                let full = worker.step(|_, m, out: &mut Option<()>| {
                    batch.push(m);
                    if batch.messages.len() >= BATCH_MESSAGES {
                        *out = Some(());
                    }
                });
                // The reader gone (dropped early): stop.
                if !batch.messages.is_empty() && tx.send(AheadItem::Batch(batch)).is_err() {
                    return;
                }
                if full.is_none() {
                    let (skipped, opened) = worker.chunks_skipped_opened();
                    let _ = tx.send(AheadItem::Done(Box::new((worker.seen, skipped, opened))));
                    return;
                }
            });
        match spawned {
            Ok(_) => {
                self.ahead = Some(Ahead {
                    rx,
                    back,
                    batch: Batch::default(),
                    at: 0,
                });
            }
            // No thread to be had: this one reads, as without read-ahead. (The pump went into
            // the closure that was not run; the stream ends with that said.)
            Err(e) => self.end(Some(format!("cannot start the read-ahead thread: {e}"))),
        }
        self
    }
}

impl<R: Read> TrialReader<R> {
    /// Chunks skipped unopened (none of their channels selected) and chunks opened, so far.
    pub fn chunks_skipped_opened(&self) -> (u64, u64) {
        (self.chunks.skipped, self.chunks.opened)
    }

    /// Reads records until `decode` puts something in its slot (it is handed each message of
    /// a selected channel); None at the end of the stream. (A slot, not a return value: a
    /// frame is 3 KB, and moving it up through the layers of options and results for every
    /// record would copy it for every record.)
    fn step<T>(
        &mut self,
        mut decode: impl FnMut(&mut Seen, &Selected<'_>, &mut Option<T>),
    ) -> Option<T> {
        let mut out = None;
        if self.ahead.is_some() {
            return self.step_ahead(decode);
        }
        let mut take = |seen: &mut Seen, opcode: u8, data: &[u8], out: &mut Option<T>| {
            if let Some(m) = seen.select(opcode, data)? {
                decode(seen, &m, out);
            }
            Ok::<(), String>(())
        };
        while !self.done {
            let TrialReader {
                pump, seen, chunks, ..
            } = self;
            let Some(pump) = pump.as_mut() else {
                self.done = true;
                break;
            };
            // The records of an opened chunk first.
            if chunks.open {
                match chunks.next_record(|opcode, data| take(seen, opcode, data, &mut out)) {
                    None => {}
                    Some(Err(e)) | Some(Ok(Err(e))) => self.end(Some(e)),
                    Some(Ok(Ok(()))) => {}
                }
                if out.is_some() {
                    return out;
                }
                continue;
            }
            // Then what the outer stream gave after that chunk.
            if let Some(stashed) = chunks.stash.take() {
                match stashed {
                    Stashed::End(error) => self.end(error),
                    Stashed::Record(op::CHUNK) => {
                        let body = std::mem::take(&mut chunks.stash_bytes);
                        chunks.wait(&body);
                        chunks.stash_bytes = body;
                    }
                    Stashed::Record(opcode) => {
                        let body = std::mem::take(&mut chunks.stash_bytes);
                        if let Err(e) = take(seen, opcode, &body, &mut out) {
                            self.end(Some(e));
                        }
                        self.chunks.stash_bytes = body;
                    }
                }
                if out.is_some() {
                    return out;
                }
                continue;
            }
            // Then the next outer record.
            let next = pump.next_record(|opcode, data| match opcode {
                op::MESSAGE_INDEX if chunks.waiting => chunks.index(seen, data),
                op::MESSAGE_INDEX => Ok(()),
                _ => {
                    if chunks.waiting && chunks.decide(seen, false) {
                        chunks.stash(opcode, data);
                        Ok(())
                    } else if opcode == op::CHUNK {
                        chunks.wait(data);
                        Ok(())
                    } else {
                        take(seen, opcode, data, &mut out)
                    }
                }
            });
            match next {
                Some(Ok(Ok(()))) => {}
                Some(Ok(Err(e))) => self.end(Some(e)),
                // The stream ended (cleanly or not) after a chunk whose indexes may be cut
                // off: the chunk is whole, so it is opened, and the end comes after it.
                None | Some(Err(_)) if chunks.waiting => {
                    let error = match next {
                        Some(Err(e)) => Some(e),
                        _ => None,
                    };
                    chunks.decide(seen, true);
                    chunks.stash = Some(Stashed::End(error));
                }
                None => self.end(None),
                Some(Err(e)) => self.end(Some(e)),
            }
            if out.is_some() {
                return out;
            }
        }
        None
    }

    /// [`TrialReader::step`] on the messages the read-ahead thread hands over.
    fn step_ahead<T>(
        &mut self,
        mut decode: impl FnMut(&mut Seen, &Selected<'_>, &mut Option<T>),
    ) -> Option<T> {
        let mut out = None;
        while !self.done {
            let TrialReader { seen, ahead, .. } = self;
            let Some(ahead) = ahead.as_mut() else {
                break;
            };
            if let Some((channel, header, range)) = ahead.batch.messages.get(ahead.at) {
                let m = Selected {
                    channel: *channel,
                    header: *header,
                    data: &ahead.batch.data[range.clone()],
                };
                ahead.at += 1;
                decode(seen, &m, &mut out);
                if out.is_some() {
                    return out;
                }
                continue;
            }
            let mut used = std::mem::take(&mut ahead.batch);
            used.clear();
            let _ = ahead.back.try_send(used);
            match ahead.rx.recv() {
                Ok(AheadItem::Batch(batch)) => {
                    ahead.batch = batch;
                    ahead.at = 0;
                }
                Ok(AheadItem::Done(done)) => {
                    let (theirs, skipped, opened) = *done;
                    let ours = &mut self.seen;
                    for (n, m) in ours.recovery.counts.iter_mut().zip(theirs.recovery.counts) {
                        *n += m;
                    }
                    ours.recovery.foreign += theirs.recovery.foreign;
                    ours.recovery.undecodable += theirs.recovery.undecodable;
                    ours.recovery.complete = theirs.recovery.complete;
                    ours.recovery.error = theirs.recovery.error;
                    ours.records = theirs.records;
                    ours.kept = theirs.kept;
                    self.chunks.skipped = skipped;
                    self.chunks.opened = opened;
                    self.done = true;
                }
                Err(_) => self.end(Some("the read-ahead thread stopped".to_owned())),
            }
        }
        None
    }

    /// The stream ends: cleanly (complete unless an error was noted) or with `error`.
    fn end(&mut self, error: Option<String>) {
        self.done = true;
        match error {
            Some(e) => self.seen.recovery.error = Some(e),
            None => self.seen.recovery.complete = self.seen.recovery.error.is_none(),
        }
    }
}

impl<R: Read> Iterator for TrialReader<R> {
    type Item = Result<ReadMessage, ReadError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.step(Seen::message)
    }
}

/// The bus payloads of a [`TrialReader`] (see [`TrialReader::samples`]).
pub struct Samples<'a, R: Read>(&'a mut TrialReader<R>);

impl<R: Read> Iterator for Samples<'_, R> {
    type Item = Sample;

    fn next(&mut self) -> Option<Sample> {
        self.0.step(Seen::sample)
    }
}

/// Metadata and attachments found at the head of a trial file (see the [module docs](self)).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct TrialHead {
    /// The file.
    pub path: PathBuf,
    /// Metadata records by name (`onav`, `parameters`).
    pub metadata: Metadata,
    /// Attachments (the logger attaches the stack config).
    pub attachments: Vec<AttachedFile>,
    /// What stopped the read before the first chunk of messages (a file cut short in its
    /// head), if anything.
    pub error: Option<String>,
}

impl TrialHead {
    /// Reads the head of the file at `path`.
    pub fn read(path: &Path) -> Result<TrialHead, ReadError> {
        let file = File::open(path).map_err(|source| ReadError::Open {
            path: path.to_owned(),
            source,
        })?;
        TrialHead::from_source(file, path)
    }

    /// Reads the head of a file from any byte source (`path` names it).
    pub fn from_source(source: impl Read, path: &Path) -> Result<TrialHead, ReadError> {
        // The writer puts its schemas and channels in a first chunk, then the metadata and the
        // attachment, then the chunks of messages: the head ends at the first chunk after a
        // metadata record. Chunks are skipped whole, never decompressed.
        let mut pump = Pump::new(
            source,
            LinearReaderOptions::default()
                .with_emit_chunks(true)
                .with_skip_end_magic(true),
        );
        let mut kept = Kept::default();
        let mut error = None;
        let mut records = 0usize;
        while records < HEAD_RECORD_LIMIT {
            let step = pump.next_record(|opcode, data| match opcode {
                op::CHUNK if !kept.metadata.is_empty() => Ok(false),
                op::DATA_END | op::FOOTER => Ok(false),
                op::METADATA | op::ATTACHMENT => kept.keep(opcode, data).map(|_| true),
                _ => Ok(true),
            });
            match step {
                None | Some(Ok(Ok(false))) => break,
                Some(Ok(Ok(true))) => records += 1,
                Some(Err(e)) | Some(Ok(Err(e))) => {
                    if records == 0 {
                        return Err(ReadError::NotMcap {
                            path: path.to_owned(),
                            detail: e,
                        });
                    }
                    error = Some(e);
                    break;
                }
            }
        }
        Ok(TrialHead {
            path: path.to_owned(),
            metadata: kept.metadata,
            attachments: kept.attachments,
            error,
        })
    }

    /// The `onav` metadata record (name, scenario, host, start time, writer options).
    pub fn onav(&self) -> Option<&BTreeMap<String, String>> {
        self.metadata.get("onav")
    }

    /// The attached stack config (the first attachment).
    pub fn config(&self) -> Option<&AttachedFile> {
        self.attachments.first()
    }

    /// The trial's name from the `onav` metadata, if recorded.
    pub fn name(&self) -> Option<&str> {
        self.onav().and_then(|m| m.get("name")).map(String::as_str)
    }

    /// When the trial started (`start_unix_ns` and `start_monotonic_ns`), if recorded.
    pub fn start(&self) -> Option<TrialStart> {
        let onav = self.onav()?;
        let ns = |key: &str| onav.get(key).and_then(|v| v.parse::<u64>().ok());
        Some(TrialStart {
            unix_ns: ns("start_unix_ns")?,
            monotonic_ns: ns("start_monotonic_ns")?,
            gap_ns: ns("clock_offset_gap_ns").unwrap_or(0),
        })
    }

    /// Whether the file's log and publish times are Unix ns (`log_time = unix` in the `onav`
    /// metadata); files from before that are CLOCK_MONOTONIC ns. Replay never needs to know:
    /// it times everything by the payloads' own (monotonic) stamps.
    pub fn log_time_is_unix(&self) -> bool {
        self.onav()
            .and_then(|m| m.get("log_time"))
            .is_some_and(|v| v == "unix")
    }

    /// The trial as it was described to the writer, for a copy of it: name (else
    /// `default_name`), scenario, host, parameters, the attached config and the start time.
    pub fn meta(&self, default_name: &str) -> TrialMeta {
        let onav = self.onav();
        let get = |k: &str| onav.and_then(|m| m.get(k)).cloned();
        let mut meta = TrialMeta::new(self.name().unwrap_or(default_name));
        if let Some(s) = get("scenario") {
            meta.scenario = s;
        }
        if let Some(h) = get("host") {
            meta.host = h;
        }
        meta.parameters = self.metadata.get("parameters").cloned().unwrap_or_default();
        meta.config = self.config().cloned();
        meta.start = self.start();
        meta
    }
}

/// A whole trial file, decoded (see [`read_trial`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trial {
    /// The file.
    pub path: PathBuf,
    /// `/onav/mocap/frames`, in file order.
    pub frames: Vec<MocapFrame>,
    /// `/onav/robot/cmd`.
    pub cmds: Vec<DriveCommand>,
    /// `/onav/control/state`.
    pub states: Vec<NavState>,
    /// `/onav/control/timing`.
    pub timings: Vec<TickTiming>,
    /// `/onav/trial/events`.
    pub events: Vec<TrialEvent>,
    /// `/onav/robot/sent`.
    pub sent: Vec<SentCommand>,
    /// `/cmd_vel`.
    pub cmd_vel: Vec<Twist>,
    /// `/tf`, one list of transforms per message.
    pub tf: Vec<Vec<Transform>>,
    /// `/onav/control/goal`.
    pub goals: Vec<GoalPose>,
    /// Messages per channel ([`Channel::index`]).
    pub counts: [u64; Channel::COUNT],
    /// Metadata records by name (`onav`, `parameters`, `onav_counts`).
    pub metadata: Metadata,
    /// Attachments (the configuration).
    pub attachments: Vec<AttachedFile>,
    /// The file ended properly (summary, footer, end magic); false for an unfinished file.
    pub complete: bool,
    /// What ended the stream early, for an unfinished or damaged file.
    pub error: Option<String>,
    /// Messages that failed to decode (skipped).
    pub undecodable: u64,
}

impl Trial {
    /// Messages recovered, all channels.
    pub fn messages(&self) -> u64 {
        self.counts.iter().sum()
    }
}

/// Reads a whole trial file and decodes every message, streaming through it with a
/// [`TrialReader`] of every channel, so an unfinished file gives every message of its closed
/// chunks (see [`Trial::complete`] and [`Trial::error`]), plus its metadata and attachments.
/// A file of which not one record reads is [`ReadError::NotMcap`].
pub fn read_trial(path: &Path) -> Result<Trial, ReadError> {
    let mut reader = TrialReader::open(path, Select::ALL)?;
    let mut trial = Trial {
        path: path.to_owned(),
        ..Trial::default()
    };
    for read in reader.by_ref() {
        match read.map(|r| r.message) {
            Ok(LoggedMessage::Mocap(m)) => trial.frames.push(m),
            Ok(LoggedMessage::Cmd(m)) => trial.cmds.push(m),
            Ok(LoggedMessage::State(m)) => trial.states.push(m),
            Ok(LoggedMessage::Timing(m)) => trial.timings.push(m),
            Ok(LoggedMessage::Event(m)) => trial.events.push(m),
            Ok(LoggedMessage::Sent(m)) => trial.sent.push(m),
            Ok(LoggedMessage::CmdVel(m)) => trial.cmd_vel.push(m),
            Ok(LoggedMessage::Tf(m)) => trial.tf.push(m),
            Ok(LoggedMessage::Goal(m)) => trial.goals.push(m),
            Err(e) => tracing::warn!("{}: {e}", path.display()),
        }
    }
    let TrialReader { seen, .. } = reader;
    if seen.records == 0 {
        return Err(ReadError::NotMcap {
            path: path.to_owned(),
            detail: seen.recovery.error.unwrap_or_default(),
        });
    }
    trial.metadata = seen.kept.metadata;
    trial.attachments = seen.kept.attachments;
    trial.counts = seen.recovery.counts;
    trial.complete = seen.recovery.complete;
    trial.error = seen.recovery.error;
    trial.undecodable = seen.recovery.undecodable;
    Ok(trial)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schema::tests::{
        sample_cmd, sample_frame, sample_sent, sample_state, sample_timing,
    };
    use crate::{TrialWriter, WriterOptions};

    /// A finished trial of `n` ticks of every payload, in 4 KiB chunks, with a config attached.
    fn finished_trial(dir: &Path, n: u64) -> PathBuf {
        let cfg = dir.join("lab.toml");
        std::fs::write(&cfg, "scenario = \"crossing\"\n[loop]\nrate_hz = 100\n").unwrap();
        let meta = TrialMeta::new("crash").with_config_file(&cfg).unwrap();
        let opts = WriterOptions {
            chunk_size: 4096,
            ..WriterOptions::default()
        };
        let mut w = TrialWriter::create(dir, &meta, &opts).unwrap();
        for seq in 0..n {
            w.write(&sample_frame(seq)).unwrap();
            w.write(&sample_cmd(seq)).unwrap();
            w.write(&sample_state(seq)).unwrap();
            w.write(&sample_timing(seq)).unwrap();
            w.write(&sample_sent(seq)).unwrap();
        }
        w.finish().unwrap().path
    }

    #[test]
    fn an_unfinished_file_yields_its_closed_chunks() {
        let dir = tempfile::tempdir().unwrap();
        let path = finished_trial(dir.path(), 200);
        let full = std::fs::read(&path).unwrap();
        let all = read_trial(&path).unwrap().messages();
        // Cut in the middle: everything of the chunks before the cut comes back.
        let cut = dir.path().join("cut.mcap");
        std::fs::write(&cut, &full[..full.len() / 2]).unwrap();
        let trial = read_trial(&cut).unwrap();
        assert!(!trial.complete);
        assert!(trial.error.is_some());
        assert!(
            trial.messages() > 0 && trial.messages() < all,
            "{}",
            trial.messages()
        );
        assert_eq!(trial.metadata["onav"]["name"], "crash");
        assert_eq!(trial.attachments[0].name, "lab.toml");
        for (i, frame) in trial.frames.iter().enumerate() {
            assert_eq!(*frame, sample_frame(i as u64));
        }
        let mut reader = TrialReader::open(&cut, Select::ALL).unwrap();
        let streamed = reader.by_ref().filter_map(Result::ok).count() as u64;
        assert_eq!(streamed, trial.messages());
        assert!(!reader.recovery().complete);
        assert_eq!(
            reader.recovery().to_string().split(' ').nth(1),
            Some(&*streamed.to_string())
        );
    }

    #[test]
    fn a_selection_decodes_only_its_channels_and_counts_them_all() {
        let dir = tempfile::tempdir().unwrap();
        let path = finished_trial(dir.path(), 50);
        let mut reader = TrialReader::open(&path, Select::RESIM).unwrap();
        let channels: Vec<Channel> = reader.by_ref().map(|m| m.unwrap().channel).collect();
        assert_eq!(channels.len(), 150);
        assert!(channels
            .iter()
            .all(|c| Select::RESIM.wants(*c) && !matches!(c, Channel::Tf | Channel::CmdVel)));
        let recovery = reader.recovery();
        assert!(recovery.complete);
        assert_eq!(recovery.counts[Channel::Tf.index()], 50);
        assert_eq!(recovery.counts[Channel::CmdVel.index()], 50);
        assert_eq!(recovery.counts[Channel::Goal.index()], 50);
        assert_eq!(recovery.counts[Channel::ControlTiming.index()], 50);
        // 50 each of frames, /tf, commands, sent commands, /cmd_vel, states, goals, timings.
        assert_eq!(recovery.messages(), 400);
        assert_eq!(reader.metadata()["onav_counts"]["/tf.written"], "50");
        // The derived channels' chunks were counted from their indexes, never opened.
        let (skipped, opened) = reader.chunks_skipped_opened();
        assert!(
            skipped > 0 && opened > 0,
            "{skipped} skipped, {opened} opened"
        );
        let mut all = TrialReader::open(&path, Select::ALL).unwrap();
        assert_eq!(all.by_ref().count(), 400);
        assert_eq!(all.chunks_skipped_opened(), (0, skipped + opened));
        assert_eq!(all.recovery().counts, recovery.counts);
        // Samples: the payloads, in file order.
        let mut reader =
            TrialReader::open(&path, Select::NONE.with(Channel::ControlState)).unwrap();
        let states: Vec<Sample> = reader.samples().collect();
        assert_eq!(states[7], Sample::State(sample_state(7)));
        assert_eq!(states.len(), 50);
    }

    #[test]
    fn reading_ahead_gives_the_same_stream_counts_and_end() {
        let dir = tempfile::tempdir().unwrap();
        let path = finished_trial(dir.path(), 300);
        let full = std::fs::read(&path).unwrap();
        let cut = dir.path().join("cut.mcap");
        std::fs::write(&cut, &full[..full.len() * 2 / 3]).unwrap();
        for file in [&path, &cut] {
            for select in [Select::RESIM, Select::ALL, Select::NONE.with(Channel::Tf)] {
                let mut here = TrialReader::open(file, select).unwrap();
                let mut ahead = TrialReader::open(file, select).unwrap().read_ahead();
                let a: Vec<Sample> = here.samples().collect();
                let b: Vec<Sample> = ahead.samples().collect();
                assert_eq!(a, b);
                assert_eq!(here.recovery(), ahead.recovery());
                assert_eq!(here.metadata(), ahead.metadata());
                assert_eq!(here.chunks_skipped_opened(), ahead.chunks_skipped_opened());
                let mut here = TrialReader::open(file, select).unwrap();
                let ahead = TrialReader::open(file, select).unwrap().read_ahead();
                let a: Vec<ReadMessage> = here.by_ref().map(Result::unwrap).collect();
                let b: Vec<ReadMessage> = ahead.map(Result::unwrap).collect();
                assert_eq!(a, b);
            }
        }
        // Dropped before its end: the thread stops.
        let mut ahead = TrialReader::open(&path, Select::ALL).unwrap().read_ahead();
        assert!(ahead.next().is_some());
        drop(ahead);
    }

    #[test]
    fn the_head_holds_the_metadata_and_config_and_keeps_the_start_time() {
        let dir = tempfile::tempdir().unwrap();
        let path = finished_trial(dir.path(), 20);
        let head = TrialHead::read(&path).unwrap();
        assert_eq!(head.error, None);
        assert_eq!(head.name(), Some("crash"));
        assert_eq!(head.config().unwrap().name, "lab.toml");
        assert!(
            !head.metadata.contains_key("onav_counts"),
            "the head stops before the chunks"
        );
        let meta = head.meta("x");
        assert_eq!(meta.scenario, "crossing");
        assert_eq!(meta.parameters["loop.rate_hz"], "100");
        let start = meta.start.unwrap();
        let onav = head.onav().unwrap();
        assert_eq!(onav["start_unix_ns"], start.unix_ns.to_string());
        assert_eq!(onav["start_monotonic_ns"], start.monotonic_ns.to_string());
        // Not MCAP at all.
        let junk = dir.path().join("junk.mcap");
        std::fs::write(&junk, b"not an mcap file at all").unwrap();
        assert!(matches!(
            TrialHead::read(&junk),
            Err(ReadError::NotMcap { .. })
        ));
        assert!(matches!(read_trial(&junk), Err(ReadError::NotMcap { .. })));
    }
}
