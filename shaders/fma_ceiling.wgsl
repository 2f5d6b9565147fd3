// Peak f32 FMA throughput of the adapter: the ceiling benches/engine.rs compares matmul GFLOPS
// with. Not an engine kernel (it is not in engine/src/kernels/); only the benchmark builds it.
//
// Eight independent accumulators per invocation, because one dependent chain would measure FMA
// latency, not throughput: lavapipe runs 8 invocations per 256-bit vector, so each vec4 is four
// vector registers and each round issues 32 independent vector FMAs, more than the pipes x
// latency that a core needs in flight. They are named variables, not an array, because a
// private array indexed in a loop is lowered to stack memory and the loop would time loads
// and stores instead of arithmetic.
//
// Each loop iteration runs four rounds over the accumulators, because lavapipe executes a loop
// with per-iteration mask bookkeeping: with one round per iteration that overhead held the
// measured rate to about two thirds of this one (2-core Zen 4, measured back to back).
//
// Multiplier and addend come from the uniform block so the compiler cannot fold the
// recurrence; they are scalars splatted to vec4 so they take one register each. With mul < 1
// the recurrence converges to add / (1 - mul), so values stay normal (no overflow, no
// denormal slow paths) however many iterations run. Accumulators start from the invocation
// index so they differ per lane: a value that is uniform across the workgroup could be
// computed once, scalar. The store of the sum keeps the loop from being eliminated.

struct FmaParams {
    iterations: u32,
    mul: f32,
    add: f32,
    _pad0: u32,
}

@group(0) @binding(0) var<uniform> params: FmaParams;
@group(0) @binding(1) var<storage, read_write> sums: array<vec4<f32>>;

@compute @workgroup_size(64)
fn fma_ceiling(@builtin(global_invocation_id) gid: vec3<u32>) {
    let a = vec4<f32>(params.mul);
    let b = vec4<f32>(params.add);
    let s = f32(gid.x & 1023u) * 1e-4;
    var acc0 = vec4<f32>(s, s + 0.01, s + 0.02, s + 0.03);
    var acc1 = acc0 + 0.1;
    var acc2 = acc0 + 0.2;
    var acc3 = acc0 + 0.3;
    var acc4 = acc0 + 0.4;
    var acc5 = acc0 + 0.5;
    var acc6 = acc0 + 0.6;
    var acc7 = acc0 + 0.7;
    for (var i = 0u; i < params.iterations; i++) {
        acc0 = fma(acc0, a, b);
        acc1 = fma(acc1, a, b);
        acc2 = fma(acc2, a, b);
        acc3 = fma(acc3, a, b);
        acc4 = fma(acc4, a, b);
        acc5 = fma(acc5, a, b);
        acc6 = fma(acc6, a, b);
        acc7 = fma(acc7, a, b);

        acc0 = fma(acc0, a, b);
        acc1 = fma(acc1, a, b);
        acc2 = fma(acc2, a, b);
        acc3 = fma(acc3, a, b);
        acc4 = fma(acc4, a, b);
        acc5 = fma(acc5, a, b);
        acc6 = fma(acc6, a, b);
        acc7 = fma(acc7, a, b);

        acc0 = fma(acc0, a, b);
        acc1 = fma(acc1, a, b);
        acc2 = fma(acc2, a, b);
        acc3 = fma(acc3, a, b);
        acc4 = fma(acc4, a, b);
        acc5 = fma(acc5, a, b);
        acc6 = fma(acc6, a, b);
        acc7 = fma(acc7, a, b);

        acc0 = fma(acc0, a, b);
        acc1 = fma(acc1, a, b);
        acc2 = fma(acc2, a, b);
        acc3 = fma(acc3, a, b);
        acc4 = fma(acc4, a, b);
        acc5 = fma(acc5, a, b);
        acc6 = fma(acc6, a, b);
        acc7 = fma(acc7, a, b);
    }
    sums[gid.x] = ((acc0 + acc1) + (acc2 + acc3)) + ((acc4 + acc5) + (acc6 + acc7));
}
