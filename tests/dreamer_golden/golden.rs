//! Reading the golden files and comparing numbers.

use base64::Engine;
use burn::tensor::{Device, Tensor, TensorData};
use serde_json::Value;

/// A golden file of `tests/golden/dreamer/`.
pub fn load(name: &str) -> Value {
    let path = format!("{}/tests/golden/dreamer/{name}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"))
}

pub fn floats(v: &Value) -> Vec<f32> {
    v.as_array()
        .expect("an array")
        .iter()
        .map(|x| x.as_f64().expect("a number") as f32)
        .collect()
}

pub fn tensor1(values: &[f32]) -> Tensor<1> {
    Tensor::from_data(TensorData::new(values.to_vec(), [values.len()]), &Device::flex())
}

pub fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().expect("f32")
}

/// An array the generator packed: its shape and its values (little-endian
/// f32, base64).
#[derive(Clone, Debug)]
pub struct Packed {
    pub shape: Vec<usize>,
    pub values: Vec<f32>,
}

impl Packed {
    pub fn of(v: &Value) -> Self {
        let shape = v["shape"]
            .as_array()
            .unwrap_or_else(|| panic!("a packed array: {v}"))
            .iter()
            .map(|d| d.as_u64().expect("a dimension") as usize)
            .collect::<Vec<_>>();
        let bytes = base64::engine::general_purpose::STANDARD
            .decode(v["f32"].as_str().expect("base64 text"))
            .expect("valid base64");
        let values: Vec<f32> = bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        assert_eq!(values.len(), shape.iter().product::<usize>(), "{shape:?}");
        Self { shape, values }
    }

    pub fn tensor<const D: usize>(&self, shape: [usize; D], device: &Device) -> Tensor<D> {
        assert_eq!(
            shape.iter().product::<usize>(),
            self.values.len(),
            "{shape:?} from {:?}",
            self.shape
        );
        Tensor::from_data(TensorData::new(self.values.clone(), shape), device)
    }
}

/// `got` agrees with `want` to `rel` of the larger magnitude (or `rel`
/// absolutely, near zero).
pub fn assert_close(what: &str, got: &[f32], want: &[f32], rel: f32) {
    assert_close_to(what, got, want, rel, 1.0);
}

/// `got` agrees with `want` to `rel` of the larger magnitude, or of
/// `scale` where both are smaller (for quantities of a known size, such as
/// parameter changes of about the learning rate).
pub fn assert_close_to(what: &str, got: &[f32], want: &[f32], rel: f32, scale: f32) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    let mut worst = (0.0f32, 0usize);
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let tolerance = rel * g.abs().max(w.abs()).max(scale);
        assert!(
            (g - w).abs() <= tolerance,
            "{what}[{i}]: {g} here, {w} in the reference (tolerance {tolerance})"
        );
        let off = (g - w).abs() / g.abs().max(w.abs()).max(scale);
        if off > worst.0 {
            worst = (off, i);
        }
    }
    if std::env::var_os("GOLDEN_VERBOSE").is_some() {
        eprintln!("{what}: worst relative difference {:.2e} at {}", worst.0, worst.1);
    }
}
