//! Optimiser helpers: gradient clipping by the global norm over all of a
//! module's parameters, as DreamerV3 does (burn's own `GradientClipping`
//! clips each tensor by its own norm), and slow-copy (EMA) updates.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::Tensor;

/// Sums the squares of every gradient of a module.
struct SquaredNorm<'a> {
    grads: &'a GradientsParams,
    total: Option<Tensor<1>>,
}

impl ModuleVisitor for SquaredNorm<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(grad) = self.grads.get::<D>(param.id) {
            let squares = grad.square().sum();
            self.total = Some(match self.total.take() {
                Some(total) => total + squares,
                None => squares,
            });
        }
    }
}

/// Multiplies every gradient of a module by a factor.
struct Scale<'a> {
    grads: &'a mut GradientsParams,
    factor: f32,
}

impl ModuleVisitor for Scale<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(grad) = self.grads.remove::<D>(param.id) {
            self.grads.register(param.id, grad.mul_scalar(self.factor));
        }
    }
}

/// The global L2 norm of a module's gradients.
pub fn global_norm<M: Module>(module: &M, grads: &GradientsParams) -> f32 {
    let mut visitor = SquaredNorm { grads, total: None };
    module.visit(&mut visitor);
    visitor.total.map_or(0.0, |total| total.sqrt().into_scalar::<f32>())
}

/// Scales all gradients down together when their global norm exceeds
/// `max_norm`. Returns the norm before clipping (for metrics and for
/// catching non-finite gradients).
pub fn clip_global_norm<M: Module>(module: &M, mut grads: GradientsParams, max_norm: f32) -> (GradientsParams, f32) {
    let norm = global_norm(module, &grads);
    if norm.is_finite() && norm > max_norm {
        let mut scale = Scale {
            grads: &mut grads,
            factor: max_norm / norm,
        };
        module.visit(&mut scale);
    }
    (grads, norm)
}

/// `n` rows split into `parts` contiguous ranges of nearly equal length
/// (at least one part, at most `n`), in order: how an update divides its
/// batch among threads.
pub fn split_rows(n: usize, parts: usize) -> Vec<std::ops::Range<usize>> {
    let parts = parts.clamp(1, n.max(1));
    (0..parts).map(|i| i * n / parts..(i + 1) * n / parts).collect()
}

/// Adds up gradients of one module computed in parts (the parts of a
/// behaviour update), parameter by parameter.
pub fn sum_gradients<M: Module>(module: &M, mut parts: Vec<GradientsParams>) -> GradientsParams {
    if parts.len() <= 1 {
        return parts.pop().unwrap_or_default();
    }
    let mut sum = Sum {
        parts,
        total: GradientsParams::new(),
    };
    module.visit(&mut sum);
    sum.total
}

struct Sum {
    parts: Vec<GradientsParams>,
    total: GradientsParams,
}

impl ModuleVisitor for Sum {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let total = self
            .parts
            .iter_mut()
            .filter_map(|part| part.remove::<D>(param.id))
            .reduce(|a, b| a + b);
        if let Some(total) = total {
            self.total.register(param.id, total);
        }
    }
}

/// Moves every parameter of `slow` a fraction `mix` towards the same
/// parameter of `fast`: slow <- (1 - mix) slow + mix fast (the slow
/// critic: mix 0.02 each update). Both must have the same structure.
pub fn ema_update<M: Module>(slow: M, fast: &M, mix: f32) -> M {
    let mut collect = Collect { values: Vec::new() };
    fast.visit(&mut collect);
    let mut mapper = Blend {
        values: collect.values.into_iter(),
        mix,
    };
    slow.map(&mut mapper)
}

/// How many of `module`'s weights are NaN or infinite, of how many.
pub fn non_finite_weights<M: Module>(module: &M) -> (usize, usize) {
    let mut count = CountNonFinite { bad: 0, all: 0 };
    module.visit(&mut count);
    (count.bad, count.all)
}

struct CountNonFinite {
    bad: usize,
    all: usize,
}

impl ModuleVisitor for CountNonFinite {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let values = param.val().into_data();
        let values = values.iter::<f32>();
        for v in values {
            self.all += 1;
            self.bad += usize::from(!v.is_finite());
        }
    }
}

/// The fast module's parameters, flattened, in visiting order.
struct Collect {
    values: Vec<Tensor<1>>,
}

impl ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let value = param.val().detach();
        let n = value.shape().num_elements();
        self.values.push(value.reshape([n]));
    }
}

struct Blend<I: Iterator<Item = Tensor<1>>> {
    values: I,
    mix: f32,
}

impl<I: Iterator<Item = Tensor<1>>> ModuleMapper for Blend<I> {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let fast = self
            .values
            .next()
            .expect("the slow and fast modules have the same parameters");
        let (id, value, mapper) = param.consume();
        let shape = value.shape();
        let blended = value.clone().detach().mul_scalar(1.0 - self.mix) + fast.reshape(shape).mul_scalar(self.mix);
        Param::from_mapped_value(id, blended, mapper)
    }
}

/// Test helpers: a module's parameters or gradients as numbers, one entry
/// per parameter in visiting order, for tests that compare two forms of a
/// computation parameter by parameter.
#[cfg(test)]
pub(crate) mod flat {
    use super::*;

    /// Each parameter's gradient in `grads`, flattened (an empty entry for a
    /// parameter without one).
    pub(crate) fn gradients<M: Module>(module: &M, grads: &GradientsParams) -> Vec<Vec<f32>> {
        struct Gradients<'a> {
            grads: &'a GradientsParams,
            values: Vec<Vec<f32>>,
        }
        impl ModuleVisitor for Gradients<'_> {
            fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
                let grad = self.grads.get::<D>(param.id);
                self.values.push(grad.map(numbers).unwrap_or_default());
            }
        }
        let mut visitor = Gradients {
            grads,
            values: Vec::new(),
        };
        module.visit(&mut visitor);
        visitor.values
    }

    /// Each parameter's values, flattened.
    pub(crate) fn parameters<M: Module>(module: &M) -> Vec<Vec<f32>> {
        struct Values(Vec<Vec<f32>>);
        impl ModuleVisitor for Values {
            fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
                self.0.push(numbers(param.val()));
            }
        }
        let mut visitor = Values(Vec::new());
        module.visit(&mut visitor);
        visitor.0
    }

    fn numbers<const D: usize>(tensor: Tensor<D>) -> Vec<f32> {
        tensor.into_data().try_to_vec::<f32>().expect("f32 parameters")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::Linear;
    use burn::tensor::{Device, TensorData};

    fn linear_with(weights: [f32; 2], device: &Device) -> Linear {
        Linear {
            weight: Param::from_tensor(Tensor::<2>::from_data(
                TensorData::new(weights.to_vec(), [2, 1]),
                device,
            )),
            bias: None,
        }
    }

    fn weight_gradient(grads: &GradientsParams, layer: &Linear) -> Vec<f32> {
        grads
            .get::<2>(layer.weight.id)
            .unwrap()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap()
    }

    #[test]
    fn clipping_scales_all_gradients_by_the_global_norm() {
        let device = Device::flex().autodiff();
        let layer = linear_with([0.0, 0.0], &device);
        // d/dw sum(x w) = x = [3, 4]: global norm 5.
        let x = Tensor::<2>::from_data(TensorData::new(vec![3.0f32, 4.0], [1, 2]), &device);
        let grads = GradientsParams::from_grads(layer.forward(x.clone()).sum().backward(), &layer);
        let (clipped, norm) = clip_global_norm(&layer, grads, 1.0);
        assert!((norm - 5.0).abs() < 1e-6);
        let g = weight_gradient(&clipped, &layer);
        assert!((g[0] - 0.6).abs() < 1e-6 && (g[1] - 0.8).abs() < 1e-6, "{g:?}");
        // Under the limit nothing changes.
        let grads = GradientsParams::from_grads(layer.forward(x).sum().backward(), &layer);
        let (kept, _) = clip_global_norm(&layer, grads, 10.0);
        let g = weight_gradient(&kept, &layer);
        assert_eq!(g, vec![3.0, 4.0]);
    }

    #[test]
    fn rows_split_into_contiguous_nearly_equal_parts() {
        assert_eq!(split_rows(10, 3), vec![0..3, 3..6, 6..10]);
        assert_eq!(split_rows(2, 5), vec![0..1, 1..2]);
        assert_eq!(split_rows(7, 0), vec![0..7]);
        assert_eq!(split_rows(0, 2), vec![0..0]);
    }

    #[test]
    fn gradients_of_parts_add_up_parameter_by_parameter() {
        let device = Device::flex().autodiff();
        let layer = linear_with([0.0, 0.0], &device);
        // Each part runs on its own fork, as the behaviour update's do.
        let part = |x: [f32; 2]| {
            let fork = layer.clone().fork(&device);
            let x = Tensor::<2>::from_data(TensorData::new(x.to_vec(), [1, 2]), &device);
            GradientsParams::from_grads(fork.forward(x).sum().backward(), &fork)
        };
        let total = sum_gradients(&layer, vec![part([3.0, 4.0]), part([1.0, -2.0]), part([0.5, 0.0])]);
        let g = weight_gradient(&total, &layer);
        assert_eq!(g, vec![4.5, 2.0]);
        assert!(sum_gradients(&layer, Vec::new()).is_empty());
    }

    #[test]
    fn the_slow_copy_moves_two_percent_towards_the_fast_one() {
        let device = Device::flex();
        let slow = linear_with([0.0, 1.0], &device);
        let fast = linear_with([1.0, 1.0], &device);
        let slow = ema_update(slow, &fast, 0.02);
        let w: Vec<f32> = slow.weight.val().into_data().try_to_vec::<f32>().unwrap();
        assert!((w[0] - 0.02).abs() < 1e-7 && (w[1] - 1.0).abs() < 1e-7, "{w:?}");
    }
}
