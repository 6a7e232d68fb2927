//! The tracks table on disk: `tracks.csv` (a header, one row per organism per snapshot) and
//! `tracks.parquet` (Apache Parquet, zstd, the same columns typed: `frame` uint64, `track`
//! uint32, `at_edge` and `coasting` booleans, the rest float64), both with the columns of
//! [`Row`] in its order, for pandas, polars, R or a spreadsheet.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{ArrayRef, BooleanArray, Float64Array, RecordBatch, UInt32Array, UInt64Array};
use arrow_schema::{DataType, Field, Schema};

use super::tracks::Row;

/// Why a table could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum TableError {
    /// A CSV file.
    #[error("tracks table {}", path.display())]
    Csv {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: csv::Error,
    },
    /// A Parquet file.
    #[error("tracks table {}", path.display())]
    Parquet {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

/// The columns, in order: [`Row`]'s fields.
pub const COLUMNS: [&str; 16] = [
    "frame",
    "time_s",
    "track",
    "x_mm",
    "y_mm",
    "head_x_mm",
    "head_y_mm",
    "head_height_mm",
    "heading_deg",
    "elevation_deg",
    "vergence_deg",
    "area_mm2",
    "length_mm",
    "confidence",
    "at_edge",
    "coasting",
];

/// Write `rows` as CSV to `path`.
pub fn write_csv(path: &Path, rows: &[Row]) -> Result<(), TableError> {
    let err = |source| TableError::Csv {
        path: path.to_path_buf(),
        source,
    };
    let mut w = csv::Writer::from_path(path).map_err(err)?;
    for r in rows {
        w.serialize(r).map_err(err)?;
    }
    w.flush().map_err(|e| err(e.into()))
}

/// Read a tracks CSV (as [`write_csv`] writes it; a missing or misnamed column is an error
/// naming it, with the line).
pub fn read_csv(path: &Path) -> Result<Vec<Row>, TableError> {
    let err = |source| TableError::Csv {
        path: path.to_path_buf(),
        source,
    };
    let mut r = csv::Reader::from_path(path).map_err(err)?;
    r.deserialize()
        .collect::<Result<Vec<Row>, _>>()
        .map_err(err)
}

/// Write `rows` as Parquet to `path`.
pub fn write_parquet(path: &Path, rows: &[Row]) -> Result<(), TableError> {
    let err = |e: Box<dyn std::error::Error + Send + Sync>| TableError::Parquet {
        path: path.to_path_buf(),
        source: e,
    };
    let f64s = |get: fn(&Row) -> f64| -> ArrayRef {
        Arc::new(Float64Array::from_iter_values(rows.iter().map(get)))
    };
    let columns: Vec<ArrayRef> = vec![
        Arc::new(UInt64Array::from_iter_values(rows.iter().map(|r| r.frame))),
        f64s(|r| r.time_s),
        Arc::new(UInt32Array::from_iter_values(rows.iter().map(|r| r.track))),
        f64s(|r| r.x_mm),
        f64s(|r| r.y_mm),
        f64s(|r| r.head_x_mm),
        f64s(|r| r.head_y_mm),
        f64s(|r| r.head_height_mm),
        f64s(|r| r.heading_deg),
        f64s(|r| r.elevation_deg),
        f64s(|r| r.vergence_deg),
        f64s(|r| r.area_mm2),
        f64s(|r| r.length_mm),
        f64s(|r| r.confidence),
        Arc::new(BooleanArray::from(
            rows.iter().map(|r| r.at_edge).collect::<Vec<_>>(),
        )),
        Arc::new(BooleanArray::from(
            rows.iter().map(|r| r.coasting).collect::<Vec<_>>(),
        )),
    ];
    let fields: Vec<Field> = COLUMNS
        .iter()
        .zip(&columns)
        .map(|(name, c)| Field::new(*name, c.data_type().clone(), false))
        .collect();
    let schema = Arc::new(Schema::new(fields));
    let batch = RecordBatch::try_new(schema.clone(), columns).map_err(|e| err(e.into()))?;
    let file = std::fs::File::create(path).map_err(|e| err(e.into()))?;
    let props = parquet::file::properties::WriterProperties::builder()
        .set_compression(parquet::basic::Compression::ZSTD(
            parquet::basic::ZstdLevel::default(),
        ))
        .build();
    let mut w = parquet::arrow::ArrowWriter::try_new(file, schema, Some(props))
        .map_err(|e| err(e.into()))?;
    w.write(&batch).map_err(|e| err(e.into()))?;
    w.close().map_err(|e| err(e.into()))?;
    Ok(())
}

/// Read a tracks Parquet file (the columns by name; a missing one, or one of another type,
/// is an error naming it).
pub fn read_parquet(path: &Path) -> Result<Vec<Row>, TableError> {
    let err = |e: Box<dyn std::error::Error + Send + Sync>| TableError::Parquet {
        path: path.to_path_buf(),
        source: e,
    };
    let file = std::fs::File::open(path).map_err(|e| err(e.into()))?;
    let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file)
        .and_then(|b| b.build())
        .map_err(|e| err(e.into()))?;
    let mut rows = Vec::new();
    for batch in reader {
        let batch = batch.map_err(|e| err(e.into()))?;
        let col = |name: &str, ty: DataType| -> Result<ArrayRef, TableError> {
            let c = batch
                .column_by_name(name)
                .ok_or_else(|| err(format!("no column `{name}`").into()))?;
            if *c.data_type() != ty {
                return Err(err(format!(
                    "column `{name}` is {}, not {ty}",
                    c.data_type()
                )
                .into()));
            }
            Ok(c.clone())
        };
        let f = |name: &str| -> Result<Float64Array, TableError> {
            let c = col(name, DataType::Float64)?;
            c.as_any()
                .downcast_ref::<Float64Array>()
                .cloned()
                .ok_or_else(|| err(format!("column `{name}`").into()))
        };
        let b = |name: &str| -> Result<BooleanArray, TableError> {
            let c = col(name, DataType::Boolean)?;
            c.as_any()
                .downcast_ref::<BooleanArray>()
                .cloned()
                .ok_or_else(|| err(format!("column `{name}`").into()))
        };
        let frame = col("frame", DataType::UInt64)?;
        let frame = frame
            .as_any()
            .downcast_ref::<UInt64Array>()
            .ok_or_else(|| err("column `frame`".into()))?;
        let track = col("track", DataType::UInt32)?;
        let track = track
            .as_any()
            .downcast_ref::<UInt32Array>()
            .ok_or_else(|| err("column `track`".into()))?;
        let cols: Vec<Float64Array> = COLUMNS
            .iter()
            .filter(|c| !matches!(**c, "frame" | "track" | "at_edge" | "coasting"))
            .map(|c| f(c))
            .collect::<Result<_, _>>()?;
        let (at_edge, coasting) = (b("at_edge")?, b("coasting")?);
        for i in 0..batch.num_rows() {
            let v = |k: usize| cols[k].value(i);
            rows.push(Row {
                frame: frame.value(i),
                time_s: v(0),
                track: track.value(i),
                x_mm: v(1),
                y_mm: v(2),
                head_x_mm: v(3),
                head_y_mm: v(4),
                head_height_mm: v(5),
                heading_deg: v(6),
                elevation_deg: v(7),
                vergence_deg: v(8),
                area_mm2: v(9),
                length_mm: v(10),
                confidence: v(11),
                at_edge: at_edge.value(i),
                coasting: coasting.value(i),
            });
        }
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn rows() -> Vec<Row> {
        (0..5)
            .map(|i| Row {
                frame: i,
                time_s: i as f64 / 60.0,
                track: (i % 2) as u32,
                x_mm: 1.5 * i as f64,
                y_mm: -2.0,
                head_x_mm: 3.0,
                head_y_mm: 4.0,
                head_height_mm: 0.8,
                heading_deg: 45.0,
                elevation_deg: -5.0,
                vergence_deg: if i == 2 { f64::NAN } else { 40.0 },
                area_mm2: 2.5,
                length_mm: 4.1,
                confidence: 0.9,
                at_edge: i == 3,
                coasting: i == 4,
            })
            .collect()
    }

    fn same(a: &[Row], b: &[Row]) {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert_eq!(format!("{x:?}"), format!("{y:?}"));
        }
    }

    #[test]
    fn csv_and_parquet_read_back_as_written() {
        let dir = tempfile::tempdir().unwrap();
        let (c, p) = (dir.path().join("t.csv"), dir.path().join("t.parquet"));
        write_csv(&c, &rows()).unwrap();
        write_parquet(&p, &rows()).unwrap();
        same(&read_csv(&c).unwrap(), &rows());
        same(&read_parquet(&p).unwrap(), &rows());
        let text = std::fs::read_to_string(&c).unwrap();
        assert_eq!(text.lines().next().unwrap(), COLUMNS.join(","));
    }

    #[test]
    fn a_damaged_table_is_refused_naming_what_is_wrong() {
        let dir = tempfile::tempdir().unwrap();
        let c = dir.path().join("t.csv");
        write_csv(&c, &rows()).unwrap();
        let text = std::fs::read_to_string(&c).unwrap();
        std::fs::write(&c, text.replace("x_mm", "x")).unwrap();
        let e = read_csv(&c).unwrap_err();
        let chain = crate::error_chain(&e);
        assert!(chain.contains("x_mm") && chain.contains("t.csv"), "{chain}");
        let p = dir.path().join("t.parquet");
        std::fs::write(&p, b"PAR1 not a parquet file").unwrap();
        let chain = crate::error_chain(&read_parquet(&p).unwrap_err());
        assert!(chain.contains("t.parquet"), "{chain}");
    }
}
