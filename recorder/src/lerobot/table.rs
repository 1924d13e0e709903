//! Parquet files through arrow arrays: the data, episodes and tasks tables in the column types
//! LeRobot 0.4.4 (through Hugging Face `datasets` and pandas) writes, and typed column readers
//! that name the file and column when a column is missing or of another type.

use std::fs::File;
use std::path::Path;
use std::sync::Arc;

use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, Float64Type, Int32Type, Int64Type};
use arrow_array::{
    Array, ArrayRef, BinaryArray, FixedSizeListArray, Float32Array, Int64Array, RecordBatch,
    StringArray, StructArray,
};
use arrow_schema::{DataType, Field, Fields, Schema};
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;

use super::LeRobotError;

/// Rows per parquet row group (small groups keep the writer's memory bounded by a few dozen
/// encoded frames).
pub const ROW_GROUP_ROWS: usize = 64;

/// One column of the data table, before it becomes an arrow array.
#[derive(Debug, Clone, PartialEq)]
pub enum Column {
    /// A fixed-length float32 vector per row (`fixed_size_list<float>[dim]`), row-major.
    Vectors {
        /// Values per row.
        dim: usize,
        /// `rows * dim` values.
        values: Vec<f32>,
    },
    /// One float32 per row.
    F32(Vec<f32>),
    /// One int64 per row.
    I64(Vec<i64>),
    /// An image per row: `struct<bytes: binary, path: string>` (encoded bytes and a file name).
    Images(Vec<(Vec<u8>, String)>),
}

impl Column {
    fn into_array(self) -> Result<ArrayRef, String> {
        Ok(match self {
            Column::Vectors { dim, values } => {
                let item = Arc::new(Field::new("element", DataType::Float32, true));
                Arc::new(
                    FixedSizeListArray::try_new(
                        item,
                        dim as i32,
                        Arc::new(Float32Array::from(values)),
                        None,
                    )
                    .map_err(|e| e.to_string())?,
                )
            }
            Column::F32(v) => Arc::new(Float32Array::from(v)),
            Column::I64(v) => Arc::new(Int64Array::from(v)),
            Column::Images(v) => {
                let bytes = BinaryArray::from_iter_values(v.iter().map(|(b, _)| b.as_slice()));
                let paths = StringArray::from_iter_values(v.iter().map(|(_, p)| p.as_str()));
                Arc::new(
                    StructArray::try_new(
                        image_fields(),
                        vec![Arc::new(bytes), Arc::new(paths)],
                        None,
                    )
                    .map_err(|e| e.to_string())?,
                )
            }
        })
    }
}

/// The fields of an image column (Hugging Face `datasets.Image`).
pub fn image_fields() -> Fields {
    Fields::from(vec![
        Field::new("bytes", DataType::Binary, true),
        Field::new("path", DataType::Utf8, true),
    ])
}

/// A parquet file being written (snappy, as pyarrow writes by default).
pub struct TableWriter {
    writer: ArrowWriter<File>,
    schema: Arc<Schema>,
    path: std::path::PathBuf,
    rows: u64,
}

impl std::fmt::Debug for TableWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TableWriter")
            .field("path", &self.path)
            .field("rows", &self.rows)
            .finish_non_exhaustive()
    }
}

impl TableWriter {
    /// Creates `path` (and its folder) for rows of `columns` (name, type); `metadata` goes into
    /// the schema's key-value metadata (`huggingface`, `pandas`).
    pub fn create(
        path: &Path,
        columns: &[(String, DataType)],
        metadata: std::collections::HashMap<String, String>,
    ) -> Result<TableWriter, LeRobotError> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| LeRobotError::io(dir, e))?;
        }
        let fields: Vec<Field> = columns
            .iter()
            .map(|(n, t)| Field::new(n, t.clone(), true))
            .collect();
        let schema = Arc::new(Schema::new_with_metadata(fields, metadata));
        let file = File::create(path).map_err(|e| LeRobotError::io(path, e))?;
        let props = WriterProperties::builder()
            .set_compression(Compression::SNAPPY)
            .set_max_row_group_row_count(Some(ROW_GROUP_ROWS))
            .build();
        let writer = ArrowWriter::try_new(file, schema.clone(), Some(props))
            .map_err(|e| LeRobotError::parquet(path, e))?;
        Ok(TableWriter {
            writer,
            schema,
            path: path.to_owned(),
            rows: 0,
        })
    }

    /// Appends rows: one [`Column`] per schema column, in schema order, equally long.
    pub fn write(&mut self, columns: Vec<Column>) -> Result<(), LeRobotError> {
        let arrays = columns
            .into_iter()
            .map(Column::into_array)
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| LeRobotError::parquet(&self.path, e))?;
        let batch = RecordBatch::try_new(self.schema.clone(), arrays)
            .map_err(|e| LeRobotError::parquet(&self.path, e))?;
        self.rows += batch.num_rows() as u64;
        self.writer
            .write(&batch)
            .map_err(|e| LeRobotError::parquet(&self.path, e))
    }

    /// Appends an already built batch (its schema must be the writer's).
    pub fn write_batch(&mut self, batch: &RecordBatch) -> Result<(), LeRobotError> {
        self.rows += batch.num_rows() as u64;
        self.writer
            .write(batch)
            .map_err(|e| LeRobotError::parquet(&self.path, e))
    }

    /// The schema rows must have.
    pub fn schema(&self) -> Arc<Schema> {
        self.schema.clone()
    }

    /// Bytes written so far (row groups flushed).
    pub fn bytes_written(&self) -> usize {
        self.writer.bytes_written() + self.writer.in_progress_size()
    }

    /// Writes the footer; returns the rows written.
    pub fn finish(self) -> Result<u64, LeRobotError> {
        self.writer
            .close()
            .map_err(|e| LeRobotError::parquet(&self.path, e))?;
        Ok(self.rows)
    }
}

/// The `list<string>` array of `rows` (the episodes table's `tasks`).
pub fn string_lists(rows: &[Vec<String>]) -> ArrayRef {
    use arrow_array::builder::{ListBuilder, StringBuilder};
    let mut b = ListBuilder::new(StringBuilder::new()).with_field(Arc::new(Field::new(
        "element",
        DataType::Utf8,
        true,
    )));
    for r in rows {
        for s in r {
            b.values().append_value(s);
        }
        b.append(true);
    }
    Arc::new(b.finish())
}

/// Every row of a parquet file, as record batches.
pub fn read_all(path: &Path) -> Result<Vec<RecordBatch>, LeRobotError> {
    let file = File::open(path).map_err(|e| LeRobotError::io(path, e))?;
    ParquetRecordBatchReaderBuilder::try_new(file)
        .and_then(|b| b.build())
        .map_err(|e| LeRobotError::parquet(path, e))?
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| LeRobotError::parquet(path, e))
}

/// Typed columns of one batch of `file`, with errors naming the file and column.
#[derive(Debug, Clone, Copy)]
pub struct Columns<'a> {
    /// The parquet file (for errors).
    pub file: &'a Path,
    /// The rows.
    pub batch: &'a RecordBatch,
}

impl<'a> Columns<'a> {
    fn column(&self, name: &str) -> Result<&'a ArrayRef, LeRobotError> {
        self.batch
            .column_by_name(name)
            .ok_or_else(|| LeRobotError::field(self.file, name, "column missing"))
    }

    fn wrong(&self, name: &str, want: &str, got: &DataType) -> LeRobotError {
        LeRobotError::field(self.file, name, format!("expected {want}, found {got}"))
    }

    /// An integer column (int64 or int32) as i64.
    pub fn i64s(&self, name: &str) -> Result<Vec<i64>, LeRobotError> {
        let c = self.column(name)?;
        if let Some(a) = c.as_primitive_opt::<Int64Type>() {
            Ok(a.iter().map(|v| v.unwrap_or(0)).collect())
        } else if let Some(a) = c.as_primitive_opt::<Int32Type>() {
            Ok(a.iter().map(|v| i64::from(v.unwrap_or(0))).collect())
        } else {
            Err(self.wrong(name, "int64", c.data_type()))
        }
    }

    /// A float column (float32 or float64) as f64.
    pub fn f64s(&self, name: &str) -> Result<Vec<f64>, LeRobotError> {
        let c = self.column(name)?;
        if let Some(a) = c.as_primitive_opt::<Float32Type>() {
            Ok(a.iter().map(|v| f64::from(v.unwrap_or(f32::NAN))).collect())
        } else if let Some(a) = c.as_primitive_opt::<Float64Type>() {
            Ok(a.iter().map(|v| v.unwrap_or(f64::NAN)).collect())
        } else {
            Err(self.wrong(name, "float32", c.data_type()))
        }
    }

    /// A vector column (fixed-size or variable list of float32 or float64, `dim` values a row)
    /// as row-major f32.
    pub fn vectors(&self, name: &str, dim: usize) -> Result<Vec<f32>, LeRobotError> {
        let c = self.column(name)?;
        let rows = self.batch.num_rows();
        let (values, offsets): (ArrayRef, Vec<usize>) = if let Some(l) = c.as_fixed_size_list_opt()
        {
            let n = l.value_length() as usize;
            (l.values().clone(), (0..=rows).map(|r| r * n).collect())
        } else if let Some(l) = c.as_list_opt::<i32>() {
            let off = l.value_offsets().iter().map(|&o| o as usize).collect();
            (l.values().clone(), off)
        } else {
            return Err(self.wrong(name, "a list of float32", c.data_type()));
        };
        let flat: Vec<f32> = if let Some(a) = values.as_primitive_opt::<Float32Type>() {
            a.values().to_vec()
        } else if let Some(a) = values.as_primitive_opt::<Float64Type>() {
            a.values().iter().map(|&v| v as f32).collect()
        } else {
            return Err(self.wrong(name, "a list of float32", c.data_type()));
        };
        let mut out = Vec::with_capacity(rows * dim);
        for r in 0..rows {
            let (s, e) = (offsets[r], offsets[r + 1]);
            if e - s != dim {
                return Err(LeRobotError::field(
                    self.file,
                    name,
                    format!("row {r} has {} values, info.json says {dim}", e - s),
                ));
            }
            out.extend_from_slice(&flat[s..e]);
        }
        Ok(out)
    }

    /// An image column (`struct<bytes: binary, path: string>`): the encoded bytes of each row.
    pub fn image_bytes(&self, name: &str) -> Result<Vec<Vec<u8>>, LeRobotError> {
        let c = self.column(name)?;
        let s = c
            .as_struct_opt()
            .ok_or_else(|| self.wrong(name, "struct<bytes, path>", c.data_type()))?;
        let bytes = s
            .column_by_name("bytes")
            .ok_or_else(|| LeRobotError::field(self.file, format!("{name}.bytes"), "missing"))?;
        let get = |r: usize| -> Option<Vec<u8>> {
            if bytes.is_null(r) {
                return None;
            }
            if let Some(b) = bytes.as_binary_opt::<i32>() {
                Some(b.value(r).to_vec())
            } else {
                bytes.as_binary_opt::<i64>().map(|b| b.value(r).to_vec())
            }
        };
        (0..self.batch.num_rows())
            .map(|r| {
                get(r).ok_or_else(|| {
                    LeRobotError::field(
                        self.file,
                        format!("{name}.bytes"),
                        format!(
                            "row {r}: no embedded bytes (images stored as separate files are \
                             not supported)"
                        ),
                    )
                })
            })
            .collect()
    }

    /// A string column (utf8 or large utf8).
    pub fn strings(&self, name: &str) -> Result<Vec<String>, LeRobotError> {
        let c = self.column(name)?;
        strings_of(c).ok_or_else(|| self.wrong(name, "string", c.data_type()))
    }

    /// A `list<string>` column (the episodes table's `tasks`).
    pub fn string_lists(&self, name: &str) -> Result<Vec<Vec<String>>, LeRobotError> {
        let c = self.column(name)?;
        let l = c
            .as_list_opt::<i32>()
            .ok_or_else(|| self.wrong(name, "list<string>", c.data_type()))?;
        let values = strings_of(l.values())
            .ok_or_else(|| self.wrong(name, "list<string>", c.data_type()))?;
        Ok(l.value_offsets()
            .windows(2)
            .map(|w| values[w[0] as usize..w[1] as usize].to_vec())
            .collect())
    }
}

fn strings_of(c: &ArrayRef) -> Option<Vec<String>> {
    if let Some(a) = c.as_string_opt::<i32>() {
        Some(a.iter().map(|s| s.unwrap_or_default().to_owned()).collect())
    } else {
        c.as_string_opt::<i64>()
            .map(|a| a.iter().map(|s| s.unwrap_or_default().to_owned()).collect())
    }
}

/// The arrow type of a `fixed_size_list<float>[dim]` column.
pub fn vector_type(dim: usize) -> DataType {
    DataType::FixedSizeList(
        Arc::new(Field::new("element", DataType::Float32, true)),
        dim as i32,
    )
}

/// The arrow type of an image column.
pub fn image_type() -> DataType {
    DataType::Struct(image_fields())
}

/// The arrow type of a `list<string>` column.
pub fn string_list_type() -> DataType {
    DataType::List(Arc::new(Field::new("element", DataType::Utf8, true)))
}
