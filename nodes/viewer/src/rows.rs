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

/// One row's data, of the kind its entity holds.
#[derive(Debug)]
pub enum Row {
    /// One value (a time series).
    Scalar(f64),
    /// Strips, and one colour per strip or none (the entity's static colour). An entity's
    /// rows either all have colours or none do.
    Strips(Vec<Vec<[f32; 2]>>, Vec<Color>),
    /// Points.
    Points(Vec<[f32; 2]>),
}

impl Column {
    /// An empty column for rows like `row`.
    fn for_row(row: &Row) -> Self {
        match row {
            Row::Scalar(_) => Column::Scalars(Vec::new()),
            Row::Strips(..) => Column::Strips { strips: Vec::new(), colors: Vec::new() },
            Row::Points(_) => Column::Points(Vec::new()),
        }
    }

    /// Appends `row`; its number of instances, or `None` for a row of another kind.
    fn push(&mut self, row: Row) -> Option<usize> {
        match (self, row) {
            (Column::Scalars(v), Row::Scalar(x)) => {
                v.push(x);
                Some(1)
            }
            (Column::Strips { strips, colors }, Row::Strips(s, c)) => {
                debug_assert!(c.is_empty() || c.len() == s.len());
                let n = s.len();
                strips.extend(s);
                colors.extend(c);
                Some(n)
            }
            (Column::Points(p), Row::Points(q)) => {
                let n = q.len();
                p.extend(q);
                Some(n)
            }
            _ => None,
        }
    }
}

impl RowBuffer {
    /// Buffers one row of `path` at time `t`. A row of another kind than the entity's
    /// first (a bug in the caller) is dropped with a warning.
    pub fn push(&mut self, path: &'static str, t: RowTime, row: Row) {
        self.oldest.get_or_insert_with(Instant::now);
        let b = self.entities.entry(path).or_insert_with(|| Buffered::new(Column::for_row(&row)));
        if let Some(n) = b.column.push(row) {
            b.push_time(t, n);
            self.rows = self.rows.max(b.lengths.len());
        } else {
            tracing::warn!("rerun: {path}: a row of another kind than the entity's, dropped");
        }
    }

    /// Whether an entity holds [`MAX_ROWS`] rows or the oldest is [`MAX_DELAY`] old.
    pub fn due(&self) -> bool {
        self.rows >= MAX_ROWS || self.due_at().is_some_and(|t| Instant::now() >= t)
    }

    /// When the buffered rows are due by age ([`MAX_DELAY`] after the oldest); `None`
    /// while none is buffered.
    pub fn due_at(&self) -> Option<Instant> {
        self.oldest.map(|t| t + MAX_DELAY)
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
            let sent = b
                .columns()
                .map_err(rerun::RecordingStreamError::from)
                .and_then(|cols| rec.send_columns(*path, times, cols));
            if let Err(e) = sent {
                tracing::warn!("rerun: logging {path}: {e}");
            }
        }
        self.rows = 0;
        self.oldest = None;
    }
}

#[cfg(test)]
mod tests {
    use super::{MAX_ROWS, Row, RowBuffer};

    #[test]
    fn rows_are_counted_per_entity_and_a_row_of_another_kind_is_dropped() {
        let mut b = RowBuffer::default();
        b.push("a", (0, 0, 0), Row::Scalar(1.0));
        b.push("a", (1, 1, 0), Row::Points(vec![[0.0, 0.0]]));
        b.push("p", (0, 0, 0), Row::Points(vec![[0.0, 0.0], [1.0, 1.0]]));
        b.push("p", (1, 1, 0), Row::Points(Vec::new()));
        assert_eq!(b.entities["a"].lengths, [1], "the points row on a scalar entity is dropped");
        assert_eq!(b.entities["p"].lengths, [2, 0]);
        assert_eq!(b.entities["p"].tick, [0, 1]);
        for i in 2..MAX_ROWS as i64 {
            b.push("p", (i, i, 0), Row::Points(Vec::new()));
        }
        assert!(b.due(), "{MAX_ROWS} rows of one entity are due");
    }
}
