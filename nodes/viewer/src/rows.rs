//! Per-tick rows, buffered per entity and sent as one chunk each (`send_columns`).
//!
//! Logged one `log` call at a time, the ~20 rows of a tick were most of the viewer's CPU
//! and woke rerun's batcher thread for every row; on a 2-core machine that is CPU taken
//! from the lock-step loop. Buffered, a burst of ticks costs one chunk per entity. What
//! does not change from row to row (colours, radii, labels, draw order) is logged once,
//! as static data, by [`crate::SceneLogger::log_static`].

use rerun::{Color, LineStrips2D, Points2D, RecordingStream, Scalars, SerializedComponentColumn, TimeColumn};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// Send when an entity holds this many rows ...
pub const MAX_ROWS: usize = 1024;
/// ... or the oldest row is this old (the live node also sends after every burst of
/// about real time: this is for a graph faster than real time, and for replays).
pub const MAX_DELAY: Duration = Duration::from_millis(200);

/// The time of one row: (`sim_time` ns, tick, episode).
pub type RowTime = (i64, i64, i64);

#[derive(Debug)]
enum Column {
    /// One value per row.
    Scalars(Vec<f64>),
    /// Strips (with one colour per strip, or none) per row.
    Strips { strips: Vec<Vec<[f32; 2]>>, colors: Vec<Color> },
    /// Points per row.
    Points(Vec<[f32; 2]>),
}

#[derive(Debug)]
struct Buffered {
    sim_time_ns: Vec<i64>,
    tick: Vec<i64>,
    episode: Vec<i64>,
    /// Instances per row.
    lengths: Vec<usize>,
    column: Column,
}

impl Buffered {
    fn new(column: Column) -> Self {
        Self { sim_time_ns: Vec::new(), tick: Vec::new(), episode: Vec::new(), lengths: Vec::new(), column }
    }

    fn push_time(&mut self, t: RowTime, len: usize) {
        self.sim_time_ns.push(t.0);
        self.tick.push(t.1);
        self.episode.push(t.2);
        self.lengths.push(len);
    }

    fn columns(&mut self) -> Result<Vec<SerializedComponentColumn>, rerun::SerializationError> {
        let lengths = std::mem::take(&mut self.lengths);
        Ok(match &mut self.column {
            Column::Scalars(v) => Scalars::new(v.drain(..)).columns(lengths)?.collect(),
            Column::Strips { strips, colors } => {
                let mut a = LineStrips2D::update_fields().with_strips(strips.drain(..));
                if !colors.is_empty() {
                    a = a.with_colors(colors.drain(..));
                }
                a.columns(lengths)?.collect()
            }
            Column::Points(p) => Points2D::update_fields().with_positions(p.drain(..)).columns(lengths)?.collect(),
        })
    }
}

/// The buffered rows of every per-tick entity.
#[derive(Debug, Default)]
pub struct RowBuffer {
    entities: BTreeMap<&'static str, Buffered>,
    rows: usize,
    oldest: Option<Instant>,
}

impl RowBuffer {
    fn entry(&mut self, path: &'static str, column: impl FnOnce() -> Column) -> &mut Buffered {
        self.oldest.get_or_insert_with(Instant::now);
        self.entities.entry(path).or_insert_with(|| Buffered::new(column()))
    }

    fn counted(&mut self, n: usize) {
        self.rows = self.rows.max(n);
    }

    /// One scalar row.
    pub fn scalar(&mut self, path: &'static str, t: RowTime, v: f64) {
        let b = self.entry(path, || Column::Scalars(Vec::new()));
        b.push_time(t, 1);
        if let Column::Scalars(s) = &mut b.column {
            s.push(v);
        }
        let n = b.lengths.len();
        self.counted(n);
    }

    /// One row of strips; `colors` empty (the entity's static colour) or one per strip.
    pub fn strips(&mut self, path: &'static str, t: RowTime, strips: Vec<Vec<[f32; 2]>>, colors: Vec<Color>) {
        debug_assert!(colors.is_empty() || colors.len() == strips.len());
        let b = self.entry(path, || Column::Strips { strips: Vec::new(), colors: Vec::new() });
        b.push_time(t, strips.len());
        if let Column::Strips { strips: s, colors: c } = &mut b.column {
            s.extend(strips);
            c.extend(colors);
        }
        let n = b.lengths.len();
        self.counted(n);
    }

    /// One row of points.
    pub fn points(&mut self, path: &'static str, t: RowTime, points: Vec<[f32; 2]>) {
        let b = self.entry(path, || Column::Points(Vec::new()));
        b.push_time(t, points.len());
        if let Column::Points(p) = &mut b.column {
            p.extend(points);
        }
        let n = b.lengths.len();
        self.counted(n);
    }

    /// Whether an entity holds [`MAX_ROWS`] rows or the oldest is [`MAX_DELAY`] old.
    pub fn due(&self) -> bool {
        self.rows >= MAX_ROWS || self.oldest.is_some_and(|t| t.elapsed() >= MAX_DELAY)
    }

    /// Sends every buffered row: one chunk per entity. A chunk that cannot be built or
    /// sent is a warning (its rows are lost; the others go on).
    pub fn send(&mut self, rec: &RecordingStream) {
        for (path, b) in &mut self.entities {
            if b.lengths.is_empty() {
                continue;
            }
            let times = [
                TimeColumn::new_duration_nanos("sim_time", b.sim_time_ns.drain(..)),
                TimeColumn::new_sequence("tick", b.tick.drain(..)),
                TimeColumn::new_sequence("episode", b.episode.drain(..)),
            ];
            let sent = b.columns().map_err(rerun::RecordingStreamError::from).and_then(|cols| rec.send_columns(*path, times, cols));
            if let Err(e) = sent {
                tracing::warn!("rerun: logging {path}: {e}");
            }
        }
        self.rows = 0;
        self.oldest = None;
    }
}
