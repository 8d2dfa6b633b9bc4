//! Reading MCAP recordings back, whole or cut off (DESIGN §8): the one place that opens,
//! recovers, checks and iterates the files [`crate::recorder::Recorder`] writes. Readers of
//! demonstrations, policies' augmentation logs and trial recordings build on it.
//!
//! The file is read record by record from the start, like `mcap recover`, not through its
//! summary: a file cut off by `kill -9` or a full disk (no summary, a half-written last record)
//! yields every message before the cut, and [`ReadReport`] says how much (a warning is logged:
//! "recovered N messages up to t = … s; the file was cut off"). Chunk CRCs and the data-section
//! CRC are checked: a flipped byte is a [`ReadError::Corrupt`] naming the file and the byte
//! offset, never silently wrong data. A chunk's messages are handed out only after its CRC
//! matched.
//!
//! ```no_run
//! let mut reader = ec_rig::recording::Reader::open("runs/reach.mcap".as_ref())?;
//! for message in reader.by_ref() {
//!     let message = message?;
//!     if message.topic() == "/robot/state" {
//!         let state = message.json()?;
//!         println!("{} {}", message.time_s(), state["q"]);
//!     }
//! }
//! println!("{:?}", reader.report()); // complete, or where it was cut off
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::{op, Record};
use serde::Serialize;

#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("cannot read {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: not an MCAP file (it does not start with the MCAP magic bytes)")]
    NotMcap { path: PathBuf },
    #[error("{path}: corrupt recording at byte {offset} (after {messages} good messages): {message}")]
    Corrupt { path: PathBuf, offset: u64, messages: u64, message: String },
}

/// A channel with its schema.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Channel {
    pub id: u16,
    pub topic: String,
    pub message_encoding: String,
    /// Empty when the channel has no schema.
    pub schema_name: String,
    pub schema_encoding: String,
    pub schema: Vec<u8>,
}

/// One recorded message, owning its data.
#[derive(Debug, Clone)]
pub struct Message {
    pub channel: Arc<Channel>,
    pub sequence: u32,
    /// Log time (ns); the project writes simulated time.
    pub log_time: u64,
    pub publish_time: u64,
    pub data: Vec<u8>,
}

impl Message {
    pub fn topic(&self) -> &str {
        &self.channel.topic
    }

    /// Log time in seconds.
    pub fn time_s(&self) -> f64 {
        self.log_time as f64 * 1e-9
    }

    /// The payload parsed as JSON (every project message is JSON).
    pub fn json(&self) -> Result<serde_json::Value, serde_json::Error> {
        serde_json::from_slice(&self.data)
    }
}

/// How much of a file was read, filled in as the reader goes; final once it returned `None`.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ReadReport {
    /// Messages handed out so far.
    pub messages: u64,
    /// Log time of the latest message (s).
    pub last_time_s: Option<f64>,
    /// Every message of the file was read (its data section ended properly).
    pub complete: bool,
    /// Why reading stopped early when the file was cut off (no data end record).
    pub cut_off: Option<String>,
}

impl ReadReport {
    /// "recovered N messages up to t = … s; the file was cut off (…)".
    pub fn recovery_line(&self) -> Option<String> {
        let reason = self.cut_off.as_ref()?;
        let upto = self.last_time_s.map(|t| format!(" up to t = {t:.3} s")).unwrap_or_default();
        Some(format!("recovered {} messages{upto}; the file was cut off ({reason})", self.messages))
    }
}

enum State {
    Reading,
    /// Data end reached, or the file was cut off, or an error was returned.
    Done,
}

/// Reads one MCAP file's messages in file order; see the module docs.
pub struct Reader {
    path: PathBuf,
    file: BufReader<File>,
    len: u64,
    pos: u64,
    ends_with_magic: bool,
    crc: crc32fast::Hasher,
    schemas: HashMap<u16, (String, String, Vec<u8>)>,
    channels: HashMap<u16, Arc<Channel>>,
    metadata: BTreeMap<String, BTreeMap<String, String>>,
    pending: VecDeque<Message>,
    report: ReadReport,
    state: State,
}

/// A whole file read into memory: [`read`].
#[derive(Debug, Clone)]
pub struct Recording {
    pub path: PathBuf,
    pub messages: Vec<Message>,
    pub channels: Vec<Arc<Channel>>,
    /// Metadata records by name (the recorder writes `ec.session` and `ec.recording`).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    pub report: ReadReport,
}

/// Reads a whole file (recovering a cut-off one, failing on corruption).
pub fn read(path: &Path) -> Result<Recording, ReadError> {
    let mut reader = Reader::open(path)?;
    let messages = reader.by_ref().collect::<Result<Vec<_>, _>>()?;
    let mut channels: Vec<_> = reader.channels.values().cloned().collect();
    channels.sort_by_key(|c| c.id);
    Ok(Recording { path: path.into(), messages, channels, metadata: reader.metadata, report: reader.report })
}

enum Stop {
    CutOff(String),
    Corrupt(String),
}

impl Reader {
    pub fn open(path: &Path) -> Result<Self, ReadError> {
        let io = |source| ReadError::Io { path: path.into(), source };
        let mut file = File::open(path).map_err(io)?;
        let len = file.metadata().map_err(io)?.len();
        let magic_len = mcap::MAGIC.len() as u64;
        let mut ends_with_magic = false;
        if len >= 2 * magic_len {
            let mut tail = [0u8; 8];
            file.seek(SeekFrom::End(-(magic_len as i64))).map_err(io)?;
            file.read_exact(&mut tail).map_err(io)?;
            ends_with_magic = tail == mcap::MAGIC;
            file.seek(SeekFrom::Start(0)).map_err(io)?;
        }
        let mut file = BufReader::with_capacity(1 << 18, file);
        let head_len = len.min(magic_len) as usize;
        let mut head = vec![0u8; head_len];
        file.read_exact(&mut head).map_err(io)?;
        if head[..] != mcap::MAGIC[..head_len] {
            return Err(ReadError::NotMcap { path: path.into() });
        }
        let mut crc = crc32fast::Hasher::new();
        crc.update(&head);
        let mut reader = Self {
            path: path.into(),
            file,
            len,
            pos: head_len as u64,
            ends_with_magic,
            crc,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            metadata: BTreeMap::new(),
            pending: VecDeque::new(),
            report: ReadReport::default(),
            state: State::Reading,
        };
        if head_len < mcap::MAGIC.len() {
            reader.stop_cut_off(format!("it holds only {len} bytes"));
        }
        Ok(reader)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// How much was read so far; final once iteration ended.
    pub fn report(&self) -> &ReadReport {
        &self.report
    }

    /// Metadata records seen so far, by name.
    pub fn metadata(&self) -> &BTreeMap<String, BTreeMap<String, String>> {
        &self.metadata
    }

    /// Channels seen so far.
    pub fn channels(&self) -> impl Iterator<Item = &Arc<Channel>> {
        self.channels.values()
    }

    fn stop_cut_off(&mut self, reason: String) {
        self.state = State::Done;
        self.report.cut_off = Some(reason);
        if let Some(line) = self.report.recovery_line() {
            tracing::warn!("{}: {line}", self.path.display());
        }
    }

    fn read_exact(&mut self, buf: &mut [u8]) -> Result<(), ReadError> {
        self.file.read_exact(buf).map_err(|source| ReadError::Io { path: self.path.clone(), source })?;
        self.pos += buf.len() as u64;
        Ok(())
    }

    /// Reads the next record into `pending` (or ends). `Err` only for I/O errors.
    fn advance(&mut self) -> Result<Option<Stop>, ReadError> {
        let start = self.pos;
        let remaining = self.len - self.pos;
        if remaining < 9 {
            return Ok(Some(Stop::CutOff(if remaining == 0 {
                format!("it ends after byte {} with no data end record", self.pos)
            } else {
                format!("a record header at byte {start} is incomplete")
            })));
        }
        let mut header = [0u8; 9];
        self.read_exact(&mut header)?;
        let opcode = header[0];
        let length = u64::from_le_bytes(header[1..].try_into().expect("8 bytes"));
        if length > self.len - self.pos {
            let what = if opcode == op::CHUNK && length == u64::MAX {
                // The writer streams a chunk and fills in its length when the chunk ends.
                format!("the chunk at byte {start} was still being written")
            } else {
                format!("the record at byte {start} (opcode {opcode:#04x}) needs {length} bytes, {} remain", self.len - self.pos)
            };
            return Ok(Some(if self.ends_with_magic { Stop::Corrupt(what) } else { Stop::CutOff(what) }));
        }
        let mut body = vec![0u8; length as usize];
        self.read_exact(&mut body)?;
        if opcode != op::DATA_END {
            self.crc.update(&header);
            self.crc.update(&body);
        }
        let record = match mcap::parse_record(opcode, &body) {
            Ok(record) => record,
            Err(e) => return Ok(Some(Stop::Corrupt(format!("record at byte {start} (opcode {opcode:#04x}): {e}")))),
        };
        match record {
            Record::Chunk { header, data } => {
                let (header, data) = match checked_chunk(header, &data) {
                    Ok(chunk) => chunk,
                    Err(what) => return Ok(Some(Stop::Corrupt(format!("chunk at byte {start}: {what}")))),
                };
                let records = match mcap::read::ChunkReader::new(header, &data).and_then(|r| r.collect::<Result<Vec<_>, _>>()) {
                    Ok(records) => records,
                    Err(e) => return Ok(Some(Stop::Corrupt(format!("chunk at byte {start}: {e}")))),
                };
                for record in records {
                    if let Some(stop) = self.take(record, start) {
                        return Ok(Some(stop));
                    }
                }
            }
            Record::DataEnd(end) => {
                let computed = self.crc.clone().finalize();
                if end.data_section_crc != 0 && end.data_section_crc != computed {
                    return Ok(Some(Stop::Corrupt(format!(
                        "data section CRC mismatch (stored {:08x}, computed {computed:08x}): a byte outside the chunks changed",
                        end.data_section_crc
                    ))));
                }
                self.report.complete = true;
                self.state = State::Done;
                if !self.ends_with_magic {
                    tracing::warn!("{}: all {} messages read, but the summary after them is cut off", self.path.display(), self.report.messages);
                }
            }
            other => {
                if let Some(stop) = self.take(other, start) {
                    return Ok(Some(stop));
                }
            }
        }
        Ok(None)
    }

    fn take(&mut self, record: Record<'_>, offset: u64) -> Option<Stop> {
        match record {
            Record::Schema { header, data } => {
                self.schemas.insert(header.id, (header.name, header.encoding, data.into_owned()));
            }
            Record::Channel(c) => {
                let (schema_name, schema_encoding, schema) = match c.schema_id {
                    0 => Default::default(),
                    id => match self.schemas.get(&id) {
                        Some(s) => s.clone(),
                        None => return Some(Stop::Corrupt(format!("channel '{}' at byte {offset} names unknown schema {id}", c.topic))),
                    },
                };
                let channel = Channel { id: c.id, topic: c.topic, message_encoding: c.message_encoding, schema_name, schema_encoding, schema };
                self.channels.insert(c.id, Arc::new(channel));
            }
            Record::Message { header, data } => {
                let Some(channel) = self.channels.get(&header.channel_id) else {
                    return Some(Stop::Corrupt(format!("message at byte {offset} is on unknown channel {}", header.channel_id)));
                };
                self.pending.push_back(Message {
                    channel: channel.clone(),
                    sequence: header.sequence,
                    log_time: header.log_time,
                    publish_time: header.publish_time,
                    data: data.into_owned(),
                });
            }
            Record::Metadata(m) => {
                self.metadata.insert(m.name, m.metadata);
            }
            _ => {}
        }
        None
    }
}

impl Iterator for Reader {
    type Item = Result<Message, ReadError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(message) = self.pending.pop_front() {
                self.report.messages += 1;
                self.report.last_time_s = Some(message.time_s());
                return Some(Ok(message));
            }
            if matches!(self.state, State::Done) {
                return None;
            }
            match self.advance() {
                Ok(None) => {}
                Ok(Some(Stop::CutOff(reason))) => {
                    // Whatever the cut record held is lost; hand out what came before.
                    self.stop_cut_off(reason);
                }
                Ok(Some(Stop::Corrupt(message))) => {
                    self.state = State::Done;
                    self.pending.clear();
                    return Some(Err(ReadError::Corrupt { path: self.path.clone(), offset: self.pos, messages: self.report.messages, message }));
                }
                Err(e) => {
                    self.state = State::Done;
                    return Some(Err(e));
                }
            }
        }
    }
}

/// The largest chunk a reader unpacks: our chunks are [`crate::recorder::CHUNK_SIZE`] plus at most
/// one message (an image); a larger size is a corrupt header, not a reason to allocate it.
const MAX_CHUNK_BYTES: u64 = 256 << 20;

/// A chunk's records uncompressed, with their CRC checked before any record is parsed: a flipped
/// byte in compressed data can decode to a record length of terabytes, which the mcap crate
/// would try to allocate.
fn checked_chunk(header: mcap::records::ChunkHeader, data: &[u8]) -> Result<(mcap::records::ChunkHeader, std::borrow::Cow<'_, [u8]>), String> {
    if header.uncompressed_size > MAX_CHUNK_BYTES {
        return Err(format!("it claims {} bytes uncompressed (at most {MAX_CHUNK_BYTES} expected)", header.uncompressed_size));
    }
    let records: std::borrow::Cow<'_, [u8]> = match header.compression.as_str() {
        "" => data.into(),
        "zstd" => {
            let unpacked = zstd::bulk::decompress(data, header.uncompressed_size as usize).map_err(|e| format!("zstd: {e}"))?;
            if unpacked.len() as u64 != header.uncompressed_size {
                return Err(format!("{} bytes uncompressed, its header says {}", unpacked.len(), header.uncompressed_size));
            }
            unpacked.into()
        }
        // Other compressions (lz4) are left to the mcap crate, which checks their CRC itself.
        _ => return Ok((header, data.into())),
    };
    if header.uncompressed_crc != 0 && crc32fast::hash(&records) != header.uncompressed_crc {
        return Err(format!("CRC mismatch (stored {:08x}, computed {:08x})", header.uncompressed_crc, crc32fast::hash(&records)));
    }
    let plain = mcap::records::ChunkHeader { compression: String::new(), compressed_size: records.len() as u64, ..header };
    Ok((plain, records))
}
