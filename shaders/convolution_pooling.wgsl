// Pooling over NC(D)HW tensors (2-D runs as 3-D with D = 1) and squeeze-and-excitation.
// requires: common.wgsl

struct PoolParams {
    planes: u32,  // B · C
    count: u32,   // output positions per plane
    x_offset: u32,
    out_offset: u32,
    in_size: vec4<u32>,   // (D, H, W, ·)
    out_size: vec4<u32>,
    kernel: vec4<u32>,
    stride: vec4<u32>,
    padding: vec4<u32>,
}

// pool: 0 max, 1 average (padding counted: PyTorch's count_include_pad).
override MODE: u32 = 0u;

@group(0) @binding(0) var<uniform> pooling: PoolParams;
@group(0) @binding(1) var<storage, read> source: array<f32>;
@group(0) @binding(2) var<storage, read_write> pooled: array<f32>;

// One invocation per output element; padding is -inf for max, 0 (counted) for average.
@compute @workgroup_size(256)
fn pool(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let i = invocation_index(wid, nwg, lid, 256u);
    let total = pooling.planes * pooling.count;
    let e = min(i, total - 1u);
    let plane = e / pooling.count;
    let p = e % pooling.count;
    let os = pooling.out_size;
    let isz = pooling.in_size;
    let z0 = i32((p / (os.z * os.y)) * pooling.stride.x) - i32(pooling.padding.x);
    let y0 = i32(((p / os.z) % os.y) * pooling.stride.y) - i32(pooling.padding.y);
    let x0 = i32((p % os.z) * pooling.stride.z) - i32(pooling.padding.z);
    let kd = pooling.kernel;
    let base = pooling.x_offset + plane * isz.x * isz.y * isz.z;
    var best = -3.4028235e38;
    var nan_seen = false;
    var sum = 0.0;
    for (var kz = 0u; kz < kd.x; kz++) {
        let z = z0 + i32(kz);
        for (var ky = 0u; ky < kd.y; ky++) {
            let y = y0 + i32(ky);
            for (var kx = 0u; kx < kd.z; kx++) {
                let x = x0 + i32(kx);
                if (z >= 0 && z < i32(isz.x) && y >= 0 && y < i32(isz.y) && x >= 0 && x < i32(isz.z)) {
                    let v = source[base + (u32(z) * isz.y + u32(y)) * isz.z + u32(x)];
                    nan_seen = nan_seen || is_nan(v);
                    best = max(best, v);
                    sum += v;
                }
            }
        }
    }
    if (i < total) {
        var v = sum / f32(kd.x * kd.y * kd.z);
        if (MODE == 0u) {
            // NaN propagates as in PyTorch (sum is NaN then).
            v = select(best, sum, nan_seen);
        }
        pooled[pooling.out_offset + e] = v;
    }
}

var<workgroup> partial: array<f32, 256>;

// The mean of each (b, c) plane: one workgroup per plane, 256 lanes striding it.
@compute @workgroup_size(256)
fn channel_mean(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let plane = min(workgroup_index(wid, nwg), pooling.planes - 1u);
    let len = pooling.in_size.x * pooling.in_size.y * pooling.in_size.z;
    let base = pooling.x_offset + plane * len;
    var s = 0.0;
    for (var j = lid; j < len; j += 256u) {
        s += source[base + j];
    }
    partial[lid] = s;
    workgroupBarrier();
    for (var half = 128u; half > 0u; half >>= 1u) {
        if (lid < half) {
            partial[lid] += partial[lid + half];
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        pooled[pooling.out_offset + plane] = partial[0] / f32(len);
    }
}

struct ExciteParams {
    channels: u32,
    hidden: u32,
    plane_len: u32,
    planes: u32,
    x_offset: u32,
    mean_offset: u32,
    out_offset: u32,
    w1_offset: u32,
    b1_offset: u32,
    w2_offset: u32,
    b2_offset: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> excite: ExciteParams;
@group(0) @binding(1) var<storage, read> features: array<f32>;
@group(0) @binding(2) var<storage, read> channel_means: array<f32>;
@group(0) @binding(3) var<storage, read> fc1_weight: array<f32>;
@group(0) @binding(4) var<storage, read> fc1_bias: array<f32>;
@group(0) @binding(5) var<storage, read> fc2_weight: array<f32>;
@group(0) @binding(6) var<storage, read> fc2_bias: array<f32>;
@group(0) @binding(7) var<storage, read_write> excited: array<f32>;

var<workgroup> hidden_units: array<f32, 256>;

// x · sigmoid(fc2(relu(fc1(mean)))) for one (b, c) plane per workgroup: the small FC layers
// are recomputed per plane (C · hidden FMAs) instead of costing a dispatch and a barrier.
@compute @workgroup_size(256)
fn excite_scale(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let plane = min(workgroup_index(wid, nwg), excite.planes - 1u);
    let b = plane / excite.channels;
    let c = plane % excite.channels;
    let means = excite.mean_offset + b * excite.channels;
    for (var h = lid; h < excite.hidden; h += 256u) {
        var a = fc1_bias[excite.b1_offset + h];
        for (var k = 0u; k < excite.channels; k++) {
            a += fc1_weight[excite.w1_offset + h * excite.channels + k] * channel_means[means + k];
        }
        hidden_units[h % 256u] = max(a, 0.0);
    }
    workgroupBarrier();
    var z = fc2_bias[excite.b2_offset + c];
    for (var h = 0u; h < min(excite.hidden, 256u); h++) {
        z += fc2_weight[excite.w2_offset + c * excite.hidden + h] * hidden_units[h];
    }
    let gate = 1.0 / (1.0 + exp(-z));
    let base = plane * excite.plane_len;
    for (var j = lid; j < excite.plane_len; j += 256u) {
        excited[excite.out_offset + base + j] = features[excite.x_offset + base + j] * gate;
    }
}
