// Activation library appended to kernels that declare `// requires: elementwise_activation.wgsl`.
// Codes match `posefuse_engine::Activation::code`.

// WGSL has no erf. |x| < 0.5: Maclaurin series to x^11 (truncation < 3e-8 relative);
// otherwise Numerical Recipes' erfcc (fractional error < 1.2e-7), so exact GELU matches PyTorch.
fn erf_f32(x: f32) -> f32 {
    let ax = abs(x);
    if (ax < 0.5) {
        let t = x * x;
        let s = 1.0 + t * (-0.33333334 + t * (0.1 + t * (-0.023809524 + t * (0.0046296296 + t * (-0.00075757576)))));
        return 1.1283791671 * x * s;
    }
    // erfc(ax) = exp(-ax^2) * P(1/(1+0.5ax)) (Numerical Recipes erfcc, fractional error < 1.2e-7).
    let t = 1.0 / (1.0 + 0.5 * ax);
    let poly = -ax * ax - 1.26551223 + t * (1.00002368 + t * (0.37409196 + t * (0.09678418 +
        t * (-0.18628806 + t * (0.27886807 + t * (-1.13520398 + t * (1.48851587 +
        t * (-0.82215223 + t * 0.17087277))))))));
    let erfc = t * exp(poly);
    return sign(x) * (1.0 - erfc);
}

fn tanh_f32(x: f32) -> f32 {
    // Clamped so exp never overflows into inf/inf = NaN.
    let c = clamp(x, -15.0, 15.0);
    let e = exp(2.0 * c);
    return (e - 1.0) / (e + 1.0);
}

fn sigmoid_f32(x: f32) -> f32 {
    return 1.0 / (1.0 + exp(-x));
}

// Subnormal results (GELU and SiLU of large negative inputs, exp of very negative logits)
// flushed to zero: they change nothing at f32 tolerance, but every later multiply that
// touches a subnormal takes a microcode slow path on x86 CPUs running lavapipe.
fn flush_subnormal(x: f32) -> f32 {
    return select(x, 0.0, abs(x) < 1.17549435e-38);
}

fn apply_activation(x: f32, act: u32, param: f32) -> f32 {
    return flush_subnormal(activation_value(x, act, param));
}

fn activation_value(x: f32, act: u32, param: f32) -> f32 {
    switch act {
        case 1u: { return max(x, 0.0); }
        case 2u: { return 0.5 * x * (1.0 + erf_f32(x * 0.70710678118654752)); }
        case 3u: { return 0.5 * x * (1.0 + tanh_f32(0.79788456080286536 * (x + 0.044715 * x * x * x))); }
        case 4u: { return x * sigmoid_f32(x); }
        case 5u: { return select(x * param, x, x >= 0.0); }
        case 6u: { return sigmoid_f32(x); }
        case 7u: { return tanh_f32(x); }
        case 8u: { return exp(x); }
        case 9u: { return -x; }
        case 10u: { return sqrt(x); }
        case 11u: { return 1.0 / sqrt(x); }
        case 12u: { return abs(x); }
        case 13u: { return x * param; }
        case 14u: { return x + param; }
        // NaN stays NaN (max and min of NaN are implementation-defined in WGSL); a bit test,
        // as common.wgsl's is_nan, which this library does not require.
        case 15u: { return select(min(max(x, 0.0), param), x, (bitcast<u32>(x) & 0x7fffffffu) > 0x7f800000u); }
        default: { return x; }
    }
}
