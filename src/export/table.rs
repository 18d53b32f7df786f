//! A small columnar table written as one Parquet file, in the layout pyarrow writes and Hugging
//! Face `datasets` reads: every field optional, lists as the three-level `LIST` group
//! (`<name> (LIST) { repeated group list { optional <type> element } }`), strings as `STRING`
//! byte arrays, images as `datasets`' `Image` struct (`{bytes: binary, path: string}`).
//!
//! Invariant: every column of a [`Table`] has one entry per row ([`Table::push`] checks).

use std::path::Path;
use std::sync::Arc;

use parquet::basic::{Compression, LogicalType, Repetition, Type as Physical, ZstdLevel};
use parquet::data_type::{BoolType, ByteArray, ByteArrayType, DoubleType, FloatType, Int64Type};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::types::{Type, TypePtr};

use super::ExportError;

/// One column's values, a row each.
#[derive(Debug, Clone, PartialEq)]
pub enum Column {
    F32(Vec<f32>),
    F64(Vec<f64>),
    I64(Vec<i64>),
    Bool(Vec<bool>),
    Text(Vec<String>),
    /// A list of floats per row (all rows the same width in LeRobot's use, not required here).
    F32List(Vec<Vec<f32>>),
    F64List(Vec<Vec<f64>>),
    I64List(Vec<Vec<i64>>),
    TextList(Vec<Vec<String>>),
    /// An encoded image (PNG, JPEG) per row, as `datasets`' `Image` feature.
    Image(Vec<Vec<u8>>),
}

impl Column {
    fn len(&self) -> usize {
        match self {
            Column::F32(v) => v.len(),
            Column::F64(v) => v.len(),
            Column::I64(v) => v.len(),
            Column::Bool(v) => v.len(),
            Column::Text(v) => v.len(),
            Column::F32List(v) => v.len(),
            Column::F64List(v) => v.len(),
            Column::I64List(v) => v.len(),
            Column::TextList(v) => v.len(),
            Column::Image(v) => v.len(),
        }
    }

    /// The column's Parquet schema node.
    fn schema(&self, name: &str) -> parquet::errors::Result<TypePtr> {
        let leaf = |name: &str, physical: Physical, logical: Option<LogicalType>| {
            Type::primitive_type_builder(name, physical)
                .with_repetition(Repetition::OPTIONAL)
                .with_logical_type(logical)
                .build()
                .map(Arc::new)
        };
        let list = |element: TypePtr| -> parquet::errors::Result<TypePtr> {
            let repeated = Type::group_type_builder("list")
                .with_repetition(Repetition::REPEATED)
                .with_fields(vec![element])
                .build()?;
            Type::group_type_builder(name)
                .with_repetition(Repetition::OPTIONAL)
                .with_logical_type(Some(LogicalType::List))
                .with_fields(vec![Arc::new(repeated)])
                .build()
                .map(Arc::new)
        };
        match self {
            Column::F32(_) => leaf(name, Physical::FLOAT, None),
            Column::F64(_) => leaf(name, Physical::DOUBLE, None),
            Column::I64(_) => leaf(name, Physical::INT64, None),
            Column::Bool(_) => leaf(name, Physical::BOOLEAN, None),
            Column::Text(_) => leaf(name, Physical::BYTE_ARRAY, Some(LogicalType::String)),
            Column::F32List(_) => list(leaf("element", Physical::FLOAT, None)?),
            Column::F64List(_) => list(leaf("element", Physical::DOUBLE, None)?),
            Column::I64List(_) => list(leaf("element", Physical::INT64, None)?),
            Column::TextList(_) => {
                list(leaf("element", Physical::BYTE_ARRAY, Some(LogicalType::String))?)
            }
            Column::Image(_) => Type::group_type_builder(name)
                .with_repetition(Repetition::OPTIONAL)
                .with_fields(vec![
                    leaf("bytes", Physical::BYTE_ARRAY, None)?,
                    leaf("path", Physical::BYTE_ARRAY, Some(LogicalType::String))?,
                ])
                .build()
                .map(Arc::new),
        }
    }
}

/// Definition and repetition levels of a list column whose rows and elements are all present:
/// an empty list is defined down to its optional group (1), an element down to itself (3:
/// optional group, repeated group, optional element); repetition 0 starts a row.
fn list_levels(lengths: impl Iterator<Item = usize>) -> (Vec<i16>, Vec<i16>) {
    let (mut definition, mut repetition) = (Vec::new(), Vec::new());
    for n in lengths {
        if n == 0 {
            definition.push(1);
            repetition.push(0);
        }
        for i in 0..n {
            definition.push(3);
            repetition.push(if i == 0 { 0 } else { 1 });
        }
    }
    (definition, repetition)
}

/// Named columns of equal length, in order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Table {
    rows: usize,
    columns: Vec<(String, Column)>,
    /// The file's key-value metadata (pandas keeps its index description there).
    metadata: Vec<(String, String)>,
}

impl Table {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a column; the first sets the row count, the rest must match it.
    pub fn push(&mut self, name: impl Into<String>, column: Column) -> Result<(), ExportError> {
        let name = name.into();
        if !self.columns.is_empty() && column.len() != self.rows {
            return Err(ExportError::Internal(format!(
                "column {name} has {} rows, the table {}",
                column.len(),
                self.rows
            )));
        }
        if self.columns.iter().any(|(n, _)| *n == name) {
            return Err(ExportError::Internal(format!("column {name} twice")));
        }
        self.rows = column.len();
        self.columns.push((name, column));
        Ok(())
    }

    /// Sets a key of the file's key-value metadata.
    pub fn set_metadata(&mut self, key: impl Into<String>, value: impl Into<String>) {
        self.metadata.push((key.into(), value.into()));
    }

    /// Writes the table to `path` as one row group, zstd-compressed.
    pub fn write(&self, path: &Path) -> Result<(), ExportError> {
        let io_error = |source| ExportError::Io { path: path.to_path_buf(), cause: source };
        let parquet_error = |e: parquet::errors::ParquetError| ExportError::Parquet {
            path: path.to_path_buf(),
            detail: e.to_string(),
        };
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(io_error)?;
        }
        let fields = self
            .columns
            .iter()
            .map(|(name, column)| column.schema(name))
            .collect::<Result<Vec<_>, _>>()
            .map_err(parquet_error)?;
        let schema = Type::group_type_builder("schema")
            .with_fields(fields)
            .build()
            .map_err(parquet_error)?;
        let properties = WriterProperties::builder()
            .set_compression(Compression::ZSTD(ZstdLevel::default()))
            .set_created_by(format!("pact {}", env!("CARGO_PKG_VERSION")))
            .set_key_value_metadata(Some(
                self.metadata.iter().map(|(k, v)| KeyValue::new(k.clone(), v.clone())).collect(),
            ))
            .build();
        let file = std::fs::File::create(path).map_err(io_error)?;
        let mut writer = SerializedFileWriter::new(file, Arc::new(schema), Arc::new(properties))
            .map_err(parquet_error)?;
        let mut group = writer.next_row_group().map_err(parquet_error)?;
        for (_, column) in &self.columns {
            write_column(&mut group, column).map_err(parquet_error)?;
        }
        group.close().map_err(parquet_error)?;
        writer.close().map_err(parquet_error)?;
        Ok(())
    }
}

/// Writes one column's leaves (two for an image) into the row group, in schema order.
fn write_column<W: std::io::Write + Send>(
    group: &mut parquet::file::writer::SerializedRowGroupWriter<'_, W>,
    column: &Column,
) -> parquet::errors::Result<()> {
    let text = |s: &String| ByteArray::from(s.as_bytes().to_vec());
    match column {
        Column::F32(v) => leaf::<FloatType>(next_leaf(group)?, v, &vec![1; v.len()], None),
        Column::F64(v) => leaf::<DoubleType>(next_leaf(group)?, v, &vec![1; v.len()], None),
        Column::I64(v) => leaf::<Int64Type>(next_leaf(group)?, v, &vec![1; v.len()], None),
        Column::Bool(v) => leaf::<BoolType>(next_leaf(group)?, v, &vec![1; v.len()], None),
        Column::Text(v) => leaf::<ByteArrayType>(
            next_leaf(group)?,
            &v.iter().map(text).collect::<Vec<_>>(),
            &vec![1; v.len()],
            None,
        ),
        Column::F32List(rows) => {
            let (definition, repetition) = list_levels(rows.iter().map(Vec::len));
            leaf::<FloatType>(next_leaf(group)?, &rows.concat(), &definition, Some(&repetition))
        }
        Column::F64List(rows) => {
            let (definition, repetition) = list_levels(rows.iter().map(Vec::len));
            leaf::<DoubleType>(next_leaf(group)?, &rows.concat(), &definition, Some(&repetition))
        }
        Column::I64List(rows) => {
            let (definition, repetition) = list_levels(rows.iter().map(Vec::len));
            leaf::<Int64Type>(next_leaf(group)?, &rows.concat(), &definition, Some(&repetition))
        }
        Column::TextList(rows) => {
            let (definition, repetition) = list_levels(rows.iter().map(Vec::len));
            let values: Vec<ByteArray> = rows.iter().flatten().map(text).collect();
            leaf::<ByteArrayType>(next_leaf(group)?, &values, &definition, Some(&repetition))
        }
        Column::Image(rows) => {
            let bytes: Vec<ByteArray> = rows.iter().map(|b| ByteArray::from(b.clone())).collect();
            leaf::<ByteArrayType>(next_leaf(group)?, &bytes, &vec![2; rows.len()], None)?;
            // `path` is null: the bytes are the image.
            leaf::<ByteArrayType>(next_leaf(group)?, &[], &vec![1; rows.len()], None)
        }
    }
}

fn next_leaf<'a, W: std::io::Write + Send>(
    group: &'a mut parquet::file::writer::SerializedRowGroupWriter<'_, W>,
) -> parquet::errors::Result<parquet::file::writer::SerializedColumnWriter<'a>> {
    group.next_column()?.ok_or_else(|| {
        parquet::errors::ParquetError::General(
            "the schema has fewer leaves than the columns".into(),
        )
    })
}

fn leaf<T: parquet::data_type::DataType>(
    mut writer: parquet::file::writer::SerializedColumnWriter<'_>,
    values: &[T::T],
    definition: &[i16],
    repetition: Option<&[i16]>,
) -> parquet::errors::Result<()> {
    writer.typed::<T>().write_batch(values, Some(definition), repetition)?;
    writer.close()
}

#[cfg(test)]
mod tests {
    use parquet::file::reader::{FileReader, SerializedFileReader};
    use parquet::record::{Field, ListAccessor, RowAccessor};

    use super::*;

    #[test]
    fn list_levels_mark_row_starts_and_empty_lists() {
        let (definition, repetition) = list_levels([2, 0, 1].into_iter());
        assert_eq!(definition, vec![3, 3, 1, 3]);
        assert_eq!(repetition, vec![0, 1, 0, 0]);
    }

    #[test]
    fn a_table_reads_back_row_by_row() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/t.parquet");
        let mut table = Table::new();
        table
            .push("observation.state", Column::F32List(vec![vec![1.0, 2.0], vec![], vec![3.5]]))
            .unwrap();
        table.push("index", Column::I64(vec![0, 1, 2])).unwrap();
        table.push("next.done", Column::Bool(vec![false, false, true])).unwrap();
        table.push("timestamp", Column::F32(vec![0.0, 0.1, 0.2])).unwrap();
        table.push("from_s", Column::F64(vec![0.5, 1.5, 2.5])).unwrap();
        table.push("task", Column::Text(vec!["a".into(), "b".into(), "c".into()])).unwrap();
        table
            .push(
                "tasks",
                Column::TextList(vec![vec!["x".into(), "y".into()], vec!["z".into()], vec![]]),
            )
            .unwrap();
        table.push("image", Column::Image(vec![vec![1, 2], vec![3], vec![]])).unwrap();
        assert!(
            table.push("short", Column::I64(vec![1])).is_err(),
            "a column of another length is refused"
        );
        assert!(
            table.push("index", Column::I64(vec![1, 2, 3])).is_err(),
            "a name twice is refused"
        );
        table.set_metadata("origin", "test");
        table.write(&path).unwrap();

        let reader = SerializedFileReader::new(std::fs::File::open(&path).unwrap()).unwrap();
        assert_eq!(reader.metadata().file_metadata().num_rows(), 3);
        let metadata = reader.metadata().file_metadata().key_value_metadata().unwrap();
        assert!(
            metadata.iter().any(|kv| kv.key == "origin" && kv.value.as_deref() == Some("test"))
        );
        let rows: Vec<_> = reader.get_row_iter(None).unwrap().map(Result::unwrap).collect();
        let floats = |row: &parquet::record::Row| {
            let list = row.get_list(0).unwrap();
            (0..list.len()).map(|i| list.get_float(i).unwrap()).collect::<Vec<_>>()
        };
        assert_eq!(floats(&rows[0]), vec![1.0, 2.0]);
        assert_eq!(floats(&rows[1]), Vec::<f32>::new());
        assert_eq!(floats(&rows[2]), vec![3.5]);
        assert_eq!(rows[2].get_long(1).unwrap(), 2);
        assert!(rows[2].get_bool(2).unwrap());
        assert_eq!(rows[1].get_float(3).unwrap(), 0.1);
        assert_eq!(rows[2].get_double(4).unwrap(), 2.5);
        assert_eq!(rows[1].get_string(5).unwrap(), "b");
        let tasks = rows[0].get_list(6).unwrap();
        assert_eq!((tasks.len(), tasks.get_string(1).unwrap().as_str()), (2, "y"));
        let image = rows[0].get_group(7).unwrap();
        assert_eq!(image.get_bytes(0).unwrap().data(), &[1, 2]);
        assert!(matches!(image.get_column_iter().nth(1).unwrap().1, Field::Null), "no path");
    }
}
