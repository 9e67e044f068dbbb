//! The image encoder and decoder of DreamerV3 (2023): stride-2 4 x 4
//! convolutions halving the picture down to 4 x 4, channels doubling from
//! `cnn_depth` at each stage, each followed by LayerNorm over the channels
//! and SiLU; the decoder mirrors it with transposed convolutions. Pixels
//! come in as bytes (0 to 255) and are read as x / 255 - 0.5.
//!
//! Activations stay channels last ([N, H, W, C], the pictures' own layout)
//! from the bytes to the embedding and from the decoder's first stage to
//! the picture: the convolutions are matrix products over patches
//! (`model::patches`) and each LayerNorm normalises the last dimension
//! where it lies. The layers are burn's `Conv2d` and `ConvTranspose2d`,
//! kept for their weights (so checkpoints read as before); the embedding
//! and the decoder's first activation are read in burn's [C, H, W] order,
//! as they were when the convolutions were burn's.

use crate::model::dense;
use crate::model::norm::norm_silu;
use crate::model::patches::{self, Patches};
use burn::module::{Module, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig};
use burn::nn::{LayerNorm, Linear, PaddingConfig2d};
use burn::tensor::{Device, Tensor, TensorData};

use super::nets::{dreamer_values, layer_norm, linear};
use crate::env::TaskRng;
use crate::env::pixels::{CHANNELS, FrameShape};

/// The resolution at which the encoder stops halving (and the decoder
/// starts).
pub const MIN_RESOLUTION: usize = 4;

pub const KERNEL: usize = 4;

/// Every stage's geometry: 4 x 4 kernels, stride 2, one pixel of padding
/// (the layers are built with it and computed with it).
pub const GEOMETRY: Patches = Patches {
    kernel: KERNEL,
    stride: 2,
    padding: 1,
};

/// Convolution stages for a square picture of `size` (a power of two at
/// least [`MIN_RESOLUTION`]).
pub fn stages(size: usize) -> usize {
    (size / MIN_RESOLUTION).trailing_zeros() as usize
}

/// Channels after stage `i` (0-based) of an encoder of depth `depth`.
pub fn channels(depth: usize, i: usize) -> usize {
    depth << i
}

/// Dreamer's initialisation for a kernel laid out `shape`, with the fans a
/// convolution has (channels times kernel area).
fn kernel(shape: [usize; 4], fan_in: usize, fan_out: usize, rng: &mut TaskRng, device: &Device) -> Param<Tensor<4>> {
    let values = dreamer_values(shape.iter().product(), fan_in, fan_out, 1.0, rng);
    Param::from_tensor(Tensor::from_data(TensorData::new(values, shape), device))
}

/// Pictures [N, H * W * C] (bytes as numbers) to embeddings [N, E].
#[derive(Module, Debug)]
pub struct ConvEncoder {
    convs: Vec<Conv2d>,
    norms: Vec<LayerNorm>,
    height: usize,
    width: usize,
}

impl ConvEncoder {
    pub fn new(frame: FrameShape, depth: usize, rng: &mut TaskRng, device: &Device) -> Self {
        let stages = stages(frame.height.min(frame.width));
        let mut convs = Vec::with_capacity(stages);
        let mut norms = Vec::with_capacity(stages);
        let mut input = CHANNELS;
        for i in 0..stages {
            let output = channels(depth, i);
            let (area, pad) = (KERNEL * KERNEL, GEOMETRY.padding);
            let mut conv = Conv2dConfig::new([input, output], [KERNEL, KERNEL])
                .with_stride([GEOMETRY.stride; 2])
                .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
                .with_bias(false)
                .init(device);
            conv.weight = kernel(
                [output, input, KERNEL, KERNEL],
                input * area,
                output * area,
                rng,
                device,
            );
            convs.push(conv);
            norms.push(layer_norm(output, device));
            input = output;
        }
        Self {
            convs,
            norms,
            height: frame.height,
            width: frame.width,
        }
    }

    /// Numbers in an embedding: the last stage's channels times its area.
    pub fn output_size(&self) -> usize {
        let stages = self.convs.len();
        let last = self.convs.last().map_or(CHANNELS, |c| c.weight.dims()[0]);
        last * (self.height >> stages) * (self.width >> stages)
    }

    pub fn forward(&self, pixels: Tensor<2>) -> Tensor<2> {
        let n = pixels.dims()[0];
        let x = pixels
            .reshape([n, self.height, self.width, CHANNELS])
            .div_scalar(255.0)
            .sub_scalar(0.5);
        let x = self
            .convs
            .iter()
            .zip(&self.norms)
            .fold(x, |x, (conv, norm)| norm_silu(patches::conv2d(conv, x, GEOMETRY), norm));
        // [N, h, w, C] read as [N, C, h, w], burn's order.
        x.permute([0, 3, 1, 2]).reshape([n, self.output_size()])
    }
}

/// Features [N, F] to pictures [N, H * W * C], centred (x / 255 - 0.5, as
/// the encoder reads them).
#[derive(Module, Debug)]
pub struct ConvDecoder {
    input: Linear,
    deconvs: Vec<ConvTranspose2d>,
    /// Norms after every transposed convolution but the last.
    norms: Vec<LayerNorm>,
    start_channels: usize,
    height: usize,
    width: usize,
}

impl ConvDecoder {
    pub fn new(features: usize, frame: FrameShape, depth: usize, rng: &mut TaskRng, device: &Device) -> Self {
        let stages = stages(frame.height.min(frame.width));
        let start_channels = channels(depth, stages.saturating_sub(1));
        let (h0, w0) = (frame.height >> stages, frame.width >> stages);
        let input = linear(features, start_channels * h0 * w0, true, 1.0, rng, device);
        let mut deconvs = Vec::with_capacity(stages);
        let mut norms = Vec::with_capacity(stages);
        let mut from = start_channels;
        for i in (0..stages).rev() {
            let last = i == 0;
            let to = if last { CHANNELS } else { channels(depth, i - 1) };
            let area = KERNEL * KERNEL;
            let mut deconv = ConvTranspose2dConfig::new([from, to], [KERNEL, KERNEL])
                .with_stride([GEOMETRY.stride; 2])
                .with_padding([GEOMETRY.padding; 2])
                .with_bias(last)
                .init(device);
            deconv.weight = kernel([from, to, KERNEL, KERNEL], from * area, to * area, rng, device);
            if let Some(bias) = deconv.bias.as_mut() {
                *bias = Param::from_tensor(Tensor::zeros([to], device));
            }
            deconvs.push(deconv);
            if !last {
                norms.push(layer_norm(to, device));
            }
            from = to;
        }
        Self {
            input,
            deconvs,
            norms,
            start_channels,
            height: frame.height,
            width: frame.width,
        }
    }

    pub fn forward(&self, features: Tensor<2>) -> Tensor<2> {
        let n = features.dims()[0];
        let stages = self.deconvs.len();
        // The input layer's numbers in burn's [C, h, w] order, then
        // channels last.
        let mut x = dense::forward(&self.input, features)
            .reshape([n, self.start_channels, self.height >> stages, self.width >> stages])
            .permute([0, 2, 3, 1]);
        for (i, deconv) in self.deconvs.iter().enumerate() {
            x = patches::conv_transpose2d(deconv, x, GEOMETRY);
            if let Some(norm) = self.norms.get(i) {
                x = norm_silu(x, norm);
            }
        }
        x.reshape([n, self.height * self.width * CHANNELS])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::preset::Preset;
    use burn::tensor::Distribution;
    use rand::SeedableRng;

    #[test]
    fn stages_halve_down_to_four() {
        assert_eq!(stages(64), 4);
        assert_eq!(stages(16), 2);
        assert_eq!(stages(128), 5);
    }

    /// The shapes of every preset at 64 x 64: embedding size and a
    /// decoded picture of the input's size.
    #[test]
    fn every_preset_encodes_and_decodes_pictures_of_the_right_shape() {
        let device = Device::flex();
        let frame = FrameShape::square(64);
        for preset in Preset::ALL {
            let depth = preset.config().cnn_depth;
            let mut rng = TaskRng::seed_from_u64(0);
            let encoder = ConvEncoder::new(frame, depth, &mut rng, &device);
            assert_eq!(encoder.output_size(), depth * 8 * 4 * 4, "{preset:?}");
            if preset == Preset::Tiny || preset == Preset::Small {
                let pixels = Tensor::<2>::random([2, frame.len()], Distribution::Uniform(0.0, 255.0), &device);
                let embed = encoder.forward(pixels);
                assert_eq!(embed.dims(), [2, encoder.output_size()]);
                let decoder = ConvDecoder::new(10, frame, depth, &mut rng, &device);
                let out = decoder.forward(Tensor::random([3, 10], Distribution::Normal(0.0, 1.0), &device));
                assert_eq!(out.dims(), [3, frame.len()]);
            }
        }
    }
}
