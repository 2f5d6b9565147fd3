// Helpers every kernel family shares, appended to a kernel file by its `// requires:` line.

// Dispatches over 65535 workgroups per dimension are folded into a 2-D grid: the workgroup's
// index in the flattened grid, and an invocation's index for workgroups of `size` lanes.
fn workgroup_index(wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return wid.x + wid.y * nwg.x;
}

fn invocation_index(wid: vec3<u32>, nwg: vec3<u32>, lid: u32, size: u32) -> u32 {
    return workgroup_index(wid, nwg) * size + lid;
}

// Bit tests: `x != x` may be folded away by fast-math drivers.
fn is_nan(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7fffffffu) > 0x7f800000u;
}

fn is_finite(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7f800000u) != 0x7f800000u;
}

// Entry i of up to 8 dimensions or strides packed as array<vec4<u32>, 2>.
fn dim_of(v: array<vec4<u32>, 2>, i: u32) -> u32 {
    return v[i / 4u][i % 4u];
}

// The element offsets in two strided operands of flat index `i` over the first `rank`
// dimensions of `shape` (the last of them innermost): the division walk the broadcasting
// and copy kernels share.
fn strided_offsets(i: u32, rank: u32, shape: array<vec4<u32>, 2>, a: array<vec4<u32>, 2>,
                   b: array<vec4<u32>, 2>) -> vec2<u32> {
    var rem = i;
    var o = vec2<u32>(0u);
    for (var d = i32(rank) - 1; d >= 0; d = d - 1) {
        let n = dim_of(shape, u32(d));
        let idx = rem % n;
        rem = rem / n;
        o = o + idx * vec2<u32>(dim_of(a, u32(d)), dim_of(b, u32(d)));
    }
    return o;
}
