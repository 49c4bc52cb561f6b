// Chi-square distribution helpers for innovation gating, adaptive-noise tests and consistency
// (NEES/NIS) checks: CDF via the regularised incomplete gamma function, quantile by bisection.
// Evaluated when configuring (not per measurement); never throws.
#pragma once

namespace orthonav::estimation {

// P(X <= x) for X ~ chi-square(dof). 0 for x <= 0; NaN for dof <= 0 or non-finite input.
double chi2_cdf(double dof, double x);
// x with chi2_cdf(dof, x) = p, for p in (0, 1); relative accuracy ~1e-12.
double chi2_quantile(double dof, double p);

}  // namespace orthonav::estimation
