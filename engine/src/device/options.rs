//! How [`Gpu::new_with`] picks an adapter and what it asks the device for.

use std::sync::Arc;

use super::{AdapterSummary, DeviceError, Gpu};

/// Which adapter [`Gpu::new_with`] takes.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
#[non_exhaustive]
pub enum AdapterChoice {
    /// wgpu's pick for the power preference.
    #[default]
    Default,
    /// The first adapter whose name contains this (case-insensitive), e.g. `"llvmpipe"`.
    Name(String),
    /// The adapter at this position in the enumeration of the chosen backends (as `posefuse
    /// info` lists them).
    Index(usize),
}

/// Options for [`Gpu::new_with`]: backend, adapter, power preference, required features and
/// limits, device label. The environment variables `WGPU_BACKEND`, `WGPU_ADAPTER_NAME` and
/// `WGPU_POWER_PREF` override the backend, the adapter (by name) and the power preference when
/// set, so a deployment can redirect a binary without rebuilding it.
///
/// ```no_run
/// use posefuse_engine::{AdapterChoice, Gpu, GpuOptions};
///
/// let gpu = Gpu::new_with(
///     GpuOptions::new()
///         .backends(posefuse_engine::wgpu::Backends::VULKAN)
///         .adapter(AdapterChoice::Name("llvmpipe".into()))
///         .label("batch worker 3"),
/// )?;
/// # Ok::<(), posefuse_engine::DeviceError>(())
/// ```
#[derive(Clone, Debug)]
#[must_use]
pub struct GpuOptions {
    backends: wgpu::Backends,
    adapter: AdapterChoice,
    power_preference: wgpu::PowerPreference,
    required_features: wgpu::Features,
    required_limits: Option<wgpu::Limits>,
    label: String,
}

impl Default for GpuOptions {
    /// Primary backends, wgpu's adapter pick, high performance, no required features (timestamps
    /// and subgroups are still requested when the adapter has them), the adapter's own limits,
    /// label `posefuse`.
    fn default() -> Self {
        GpuOptions {
            backends: wgpu::Backends::PRIMARY,
            adapter: AdapterChoice::Default,
            power_preference: wgpu::PowerPreference::HighPerformance,
            required_features: wgpu::Features::empty(),
            required_limits: None,
            label: "posefuse".into(),
        }
    }
}

impl GpuOptions {
    /// The defaults ([`GpuOptions::default`]).
    pub fn new() -> Self {
        Self::default()
    }

    /// The backends searched.
    pub fn backends(mut self, backends: wgpu::Backends) -> Self {
        self.backends = backends;
        self
    }

    /// Which adapter to take.
    pub fn adapter(mut self, adapter: AdapterChoice) -> Self {
        self.adapter = adapter;
        self
    }

    /// The power preference for [`AdapterChoice::Default`].
    pub fn power_preference(mut self, preference: wgpu::PowerPreference) -> Self {
        self.power_preference = preference;
        self
    }

    /// Features the device must have (an adapter without them is an error naming them); the
    /// engine adds timestamp queries and subgroups when the adapter offers them.
    pub fn required_features(mut self, features: wgpu::Features) -> Self {
        self.required_features = features;
        self
    }

    /// Limits the device is created with (default: the adapter's own, the most it grants). Each
    /// must be within the adapter's, else an error naming the first that is not.
    pub fn required_limits(mut self, limits: wgpu::Limits) -> Self {
        self.required_limits = Some(limits);
        self
    }

    /// The device's debug label.
    pub fn label(mut self, label: impl Into<String>) -> Self {
        self.label = label.into();
        self
    }

    /// These options with the environment's overrides applied.
    fn with_env(mut self) -> Self {
        if let Some(b) = wgpu::Backends::from_env() {
            self.backends = b;
        }
        if let Ok(name) = std::env::var("WGPU_ADAPTER_NAME") {
            self.adapter = AdapterChoice::Name(name);
        }
        if let Some(p) = wgpu::PowerPreference::from_env() {
            self.power_preference = p;
        }
        self
    }
}

impl Gpu {
    /// Picks an adapter and creates a device as `options` say (headless; environment overrides
    /// applied, see [`GpuOptions`]). Blocks until the device exists; [`Gpu::new_with_async`] is
    /// the async form.
    ///
    /// # Errors
    /// [`DeviceError::NoAdapter`] when nothing matches, [`DeviceError::MissingFeatures`] and
    /// [`DeviceError::LimitTooHigh`] when the adapter cannot grant what is required,
    /// [`DeviceError::RequestDevice`] when the driver refuses.
    pub fn new_with(options: GpuOptions) -> Result<Self, DeviceError> {
        pollster::block_on(Self::new_with_async(options))
    }

    /// Async form of [`Gpu::new_with`].
    pub async fn new_with_async(options: GpuOptions) -> Result<Self, DeviceError> {
        let options = options.with_env();
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
            backends: options.backends,
            ..wgpu::InstanceDescriptor::new_without_display_handle_from_env()
        });
        let no_adapter = |choice: String| DeviceError::NoAdapter {
            backends: format!("{:?}", options.backends),
            choice,
        };
        let adapter = match &options.adapter {
            AdapterChoice::Default => instance
                .request_adapter(&wgpu::RequestAdapterOptions {
                    power_preference: options.power_preference,
                    force_fallback_adapter: false,
                    compatible_surface: None,
                    apply_limit_buckets: false,
                })
                .await
                .map_err(|_| no_adapter("any".into()))?,
            AdapterChoice::Name(name) => {
                let filter = name.to_lowercase();
                instance
                    .enumerate_adapters(options.backends)
                    .await
                    .into_iter()
                    .find(|a| a.get_info().name.to_lowercase().contains(&filter))
                    .ok_or_else(|| no_adapter(format!("name containing {name:?}")))?
            }
            AdapterChoice::Index(i) => {
                let all = instance.enumerate_adapters(options.backends).await;
                let count = all.len();
                all.into_iter()
                    .nth(*i)
                    .ok_or_else(|| no_adapter(format!("index {i} of {count}")))?
            }
        };
        let info = adapter.get_info();
        let missing = options.required_features - adapter.features();
        if !missing.is_empty() {
            return Err(DeviceError::MissingFeatures {
                adapter: info.name,
                missing: format!("{missing:?}"),
            });
        }
        let limits = match options.required_limits {
            Some(wanted) => {
                let mut first = None;
                wanted.check_limits_with_fail_fn(&adapter.limits(), true, |name, requested, allowed| {
                    first.get_or_insert((name, requested, allowed));
                });
                if let Some((limit, requested, allowed)) = first {
                    return Err(DeviceError::LimitTooHigh {
                        adapter: info.name,
                        limit,
                        requested,
                        allowed,
                    });
                }
                wanted
            }
            None => adapter.limits(),
        };
        let opportunistic = wgpu::Features::TIMESTAMP_QUERY
            | wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS
            | wgpu::Features::SUBGROUP;
        let features = options.required_features | (adapter.features() & opportunistic);
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some(&options.label),
                required_features: features,
                required_limits: limits,
                experimental_features: wgpu::ExperimentalFeatures::disabled(),
                memory_hints: wgpu::MemoryHints::Performance,
                trace: wgpu::Trace::Off,
            })
            .await
            .map_err(|source| DeviceError::RequestDevice {
                adapter: info.name.clone(),
                source,
            })?;
        let gpu = Self::build(Arc::new(device), Arc::new(queue), AdapterSummary::from_info(&info));
        gpu.log_limits();
        Ok(gpu)
    }
}
