//! Drawing particle diameters from the distributions of a scenario.

use crate::rng::Rng;
use crate::scenario::SizeSpec;

/// One diameter from `spec` (truncated distributions are redrawn until inside
/// `[min, max]`).
pub fn draw_diameter(spec: &SizeSpec, rng: &mut Rng) -> f64 {
    match spec {
        SizeSpec::Mono { diameter } => *diameter,
        SizeSpec::Uniform { min, max } => rng.range(*min, *max),
        SizeSpec::Discrete { diameters, weights } => {
            let total: f64 = weights
                .as_ref()
                .map_or(diameters.len() as f64, |w| w.iter().sum());
            let mut u = rng.uniform() * total;
            for (k, d) in diameters.iter().enumerate() {
                let w = weights.as_ref().map_or(1.0, |w| w[k]);
                if u < w {
                    return *d;
                }
                u -= w;
            }
            *diameters.last().expect("validated")
        }
        SizeSpec::Gaussian {
            mean,
            std,
            min,
            max,
        } => loop {
            let d = mean + std * rng.normal();
            if d >= *min && d <= *max {
                return d;
            }
        },
        SizeSpec::Lognormal {
            median,
            sigma,
            min,
            max,
        } => loop {
            let d = median * (sigma * rng.normal()).exp();
            if d >= *min && d <= *max {
                return d;
            }
        },
    }
}

/// Mean particle volume of a distribution, estimated by drawing (used to size fills).
pub fn mean_volume(spec: &SizeSpec) -> f64 {
    let mut rng = Rng::new(0x5eed);
    let n = 4000;
    (0..n)
        .map(|_| {
            let d = draw_diameter(spec, &mut rng);
            std::f64::consts::PI / 6.0 * d * d * d
        })
        .sum::<f64>()
        / n as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truncated_and_discrete_distributions() {
        let mut rng = Rng::new(3);
        let g = SizeSpec::Gaussian {
            mean: 1.0,
            std: 0.5,
            min: 0.8,
            max: 1.2,
        };
        assert!((0..2000).all(|_| {
            let d = draw_diameter(&g, &mut rng);
            (0.8..=1.2).contains(&d)
        }));
        let d = SizeSpec::Discrete {
            diameters: vec![1.0, 2.0],
            weights: Some(vec![3.0, 1.0]),
        };
        let big = (0..8000)
            .filter(|_| draw_diameter(&d, &mut rng) == 2.0)
            .count();
        assert!((big as f64 / 8000.0 - 0.25).abs() < 0.02, "{big}");
        let l = SizeSpec::Lognormal {
            median: 1.0,
            sigma: 0.2,
            min: 0.5,
            max: 2.0,
        };
        let mut xs: Vec<f64> = (0..4001).map(|_| draw_diameter(&l, &mut rng)).collect();
        xs.sort_by(f64::total_cmp);
        assert!((xs[2000] - 1.0).abs() < 0.03, "median {}", xs[2000]);
    }
}
