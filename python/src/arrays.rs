//! NumPy arrays in and out: `(n, 3)` float64 copies of vector fields, and the checks on arrays
//! a user hands in (type, dtype, shape, finiteness), each failing with a message that names
//! the argument and what is wrong.

use numpy::ndarray::Array2;
use numpy::{
    IntoPyArray, PyArray2, PyArrayDescrMethods, PyArrayMethods, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

type Vec3 = glam::DVec3;

/// A copy of `v` as an `(n, 3)` float64 array.
pub fn vectors_to_array<'py>(py: Python<'py>, v: &[Vec3]) -> Bound<'py, PyArray2<f64>> {
    let flat: Vec<f64> = v.iter().flat_map(|p| p.to_array()).collect();
    Array2::from_shape_vec((v.len(), 3), flat)
        .expect("n × 3 values")
        .into_pyarray(py)
}

/// A copy of `t` as an `(m, 3)` int64 array.
pub fn triangles_to_array<'py>(py: Python<'py>, t: &[[u32; 3]]) -> Bound<'py, PyArray2<i64>> {
    let flat: Vec<i64> = t.iter().flat_map(|t| t.map(i64::from)).collect();
    Array2::from_shape_vec((t.len(), 3), flat)
        .expect("m × 3 values")
        .into_pyarray(py)
}

/// The rows of `array` (named `name` in messages) as vectors: it must be a NumPy float64
/// array of shape `(rows, 3)` with finite values.
pub fn array_to_vectors(array: &Bound<'_, PyAny>, name: &str, rows: usize) -> PyResult<Vec<Vec3>> {
    let untyped = array.cast::<PyUntypedArray>().map_err(|_| {
        PyTypeError::new_err(format!(
            "{name} must be a NumPy array of shape ({rows}, 3) and dtype float64, got {}",
            type_name(array)
        ))
    })?;
    let dtype = untyped.dtype();
    if !dtype.is_equiv_to(&numpy::dtype::<f64>(array.py())) {
        return Err(PyTypeError::new_err(format!(
            "{name} must have dtype float64, got {} (convert with .astype(numpy.float64))",
            dtype.str().map(|s| s.to_string()).unwrap_or_default()
        )));
    }
    let shape = untyped.shape();
    if shape != [rows, 3] {
        let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
        let comma = if dims.len() == 1 { "," } else { "" };
        return Err(PyValueError::new_err(format!(
            "{name} must have shape ({rows}, 3), got ({}{comma})",
            dims.join(", ")
        )));
    }
    let typed = array.cast::<PyArray2<f64>>()?;
    let view = typed.readonly();
    let view = view.as_array();
    let mut out = Vec::with_capacity(rows);
    for (i, row) in view.outer_iter().enumerate() {
        let p = Vec3::new(row[0], row[1], row[2]);
        if !p.is_finite() {
            let column = (0..3).find(|&k| !row[k].is_finite()).unwrap_or(0);
            return Err(PyValueError::new_err(format!(
                "{name}[{i}, {column}] is {}: every value must be finite",
                row[column]
            )));
        }
        out.push(p);
    }
    Ok(out)
}

fn type_name(value: &Bound<'_, PyAny>) -> String {
    value
        .get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "an object".into())
}
