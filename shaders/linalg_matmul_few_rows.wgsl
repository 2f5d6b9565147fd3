// C = act(alpha * A · Bᵀ + bias) for at most 4 rows of A (a single pose, a few crops): one
// invocation per output column walks its row of B (the nn.Linear weight) once for all rows.
// The general kernels' row tiles would recompute or idle on the missing rows.
// requires: linalg_matmul_common.wgsl, elementwise_activation.wgsl, common.wgsl

// Rows of A (1 to 4): rows past it are neither loaded nor multiplied.
override ROWS: u32 = 4u;

@compute @workgroup_size(64)
fn matmul_few_rows(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let col_unclamped = invocation_index(wid, nwg, lid, 64u);
    let col = min(col_unclamped, params.n - 1u);
    let m1 = params.m - 1u;
    let rb = params.b_offset + col * params.b_ld;
    let ra0 = params.a_offset;
    let ra1 = params.a_offset + min(1u, m1) * params.a_ld;
    let ra2 = params.a_offset + min(2u, m1) * params.a_ld;
    let ra3 = params.a_offset + min(3u, m1) * params.a_ld;
    var acc0 = vec4<f32>(0.0);
    var acc1 = vec4<f32>(0.0);
    var acc2 = vec4<f32>(0.0);
    var acc3 = vec4<f32>(0.0);
    let k4 = params.k & ~3u;
    for (var k = 0u; k < k4; k = k + 4u) {
        let w = load4(VEC_B, rb + k, false);
        acc0 = acc0 + load4(VEC_A, ra0 + k, true) * w;
        if (ROWS > 1u) {
            acc1 = acc1 + load4(VEC_A, ra1 + k, true) * w;
        }
        if (ROWS > 2u) {
            acc2 = acc2 + load4(VEC_A, ra2 + k, true) * w;
        }
        if (ROWS > 3u) {
            acc3 = acc3 + load4(VEC_A, ra3 + k, true) * w;
        }
    }
    var s = vec4<f32>(dot(acc0, vec4<f32>(1.0)), dot(acc1, vec4<f32>(1.0)), dot(acc2, vec4<f32>(1.0)),
                      dot(acc3, vec4<f32>(1.0)));
    for (var k = k4; k < params.k; k = k + 1u) {
        let w = b_at(rb + k);
        s = s + vec4<f32>(a_at(ra0 + k), a_at(ra1 + k), a_at(ra2 + k), a_at(ra3 + k)) * w;
    }
    if (col_unclamped >= params.n) {
        return;
    }
    let rows = array<f32, 4>(s.x, s.y, s.z, s.w);
    for (var r = 0u; r < params.m; r = r + 1u) {
        var v = rows[r] * params.alpha;
        if (HAS_BIAS) {
            v = v + bias[params.bias_offset + col];
        }
        c[params.c_offset + r * params.c_ld + col] = apply_activation(v, ACT, params.act_param);
    }
}
