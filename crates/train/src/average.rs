//! An exponential moving average of a model's weights (Polyak averaging), kept beside the
//! trained weights: the last step's weights wander around the minimum at a constant learning
//! rate, their average sits nearer its middle.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::tensor::Tensor;
use monoba_core::MonobaModel;

/// The average's weight on its past for the update after `steps` optimiser steps:
/// `min(decay, (1 + steps) / (10 + steps))`, TensorFlow's `ExponentialMovingAverage` with
/// `num_updates`, so the first steps' average is not held near the initial weights.
pub fn decay_after(decay: f64, steps: usize) -> f64 {
    let steps = steps as f64;
    decay.min((1.0 + steps) / (10.0 + steps))
}

/// `average` moved toward `model`: `average · d + model · (1 − d)` for every parameter, `d`
/// the weight on the past. The two must be the same networks (one config); the result does
/// not track gradients.
pub fn blend(average: MonobaModel, model: &MonobaModel, d: f64) -> MonobaModel {
    struct Collect(Vec<Tensor<1>>);
    impl ModuleVisitor for Collect {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let value = param.val().detach();
            let n = value.shape().num_elements();
            self.0.push(value.reshape([n]));
        }
    }
    struct Blend {
        current: std::vec::IntoIter<Tensor<1>>,
        d: f64,
    }
    impl ModuleMapper for Blend {
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            let current = self
                .current
                .next()
                .expect("the average and the model are the same networks");
            let d = self.d;
            param.map(|past| {
                let current = current.reshape(past.shape());
                past.detach().mul_scalar(d).add(current.mul_scalar(1.0 - d))
            })
        }
    }
    let mut collect = Collect(Vec::new());
    model.visit(&mut collect);
    let count = collect.0.len();
    let mut mapper = Blend {
        current: collect.0.into_iter(),
        d,
    };
    let blended = average.map(&mut mapper);
    assert_eq!(
        mapper.current.len(),
        0,
        "the average has fewer parameters than the model's {count}"
    );
    blended
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::group::parameter_values;
    use monoba_core::ModelConfig;

    #[test]
    fn the_decay_follows_the_step_count_up_to_its_ceiling() {
        assert_eq!(decay_after(0.999, 0), 0.1);
        assert_eq!(decay_after(0.999, 8), 0.5);
        assert_eq!(decay_after(0.995, 10_000), 0.995);
        assert!((decay_after(0.995, 1789) - 1790.0 / 1799.0).abs() < 1e-12);
    }

    #[test]
    fn blending_moves_every_weight_by_the_decay() {
        let device = burn::tensor::Device::default();
        let config = ModelConfig::new().at_size(16, 48).narrowed(4, 4);
        device.seed(1);
        let a = MonobaModel::new(&config, &device);
        device.seed(2);
        let b = MonobaModel::new(&config, &device);
        let (va, vb) = (parameter_values(&a), parameter_values(&b));
        let blended = parameter_values(&blend(a, &b, 0.75));
        assert_eq!(blended.len(), va.len());
        let mut checked = 0;
        for ((x, y), z) in va.iter().zip(&vb).zip(&blended) {
            for ((x, y), z) in x.iter().zip(y).zip(z) {
                let want = 0.75 * x + 0.25 * y;
                assert!(
                    (z - want).abs() <= 1e-6 * (1.0 + want.abs()),
                    "{z} != {want}"
                );
                checked += 1;
            }
        }
        assert!(checked > 1000, "only {checked} weights compared");
        assert!(
            va != vb,
            "two seeds gave the same weights: the test compares nothing"
        );
    }
}
