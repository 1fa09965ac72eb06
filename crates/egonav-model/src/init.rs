//! Seeded parameter creation and weight maps.
//!
//! candle's own `VarMap` draws initial values from the process RNG, so two runs never start from
//! the same weights. [`ParamStore`] is a `VarBuilder` backend that draws every new parameter from a
//! ChaCha stream seeded by (run seed, parameter name): the initial weights depend on the seed and
//! the names only, not on the order in which blocks are built.

use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, Mutex};

use self::rand_distr_free::{normal, uniform};
use candle_core::{DType, Device, Result, Shape, Tensor, Var};
use candle_nn::{Init, VarBuilder};
use rand::SeedableRng as _;

/// Trainable parameters by name, created on first use from a seeded stream.
#[derive(Debug, Clone)]
pub struct ParamStore {
    vars: Arc<Mutex<BTreeMap<String, Var>>>,
    seed: u64,
    device: Device,
}

impl ParamStore {
    /// An empty store; parameters appear as models are built from [`Self::var_builder`].
    pub fn new(seed: u64, device: &Device) -> Self {
        Self { vars: Arc::new(Mutex::new(BTreeMap::new())), seed, device: device.clone() }
    }

    /// A `VarBuilder` that creates (or returns) parameters in this store.
    pub fn var_builder(&self) -> VarBuilder<'static> {
        VarBuilder::from_backend(Box::new(self.clone()), DType::F32, self.device.clone())
    }

    /// All parameters, sorted by name.
    pub fn vars(&self) -> Vec<(String, Var)> {
        match self.vars.lock() {
            Ok(v) => v.iter().map(|(k, v)| (k.clone(), v.clone())).collect(),
            Err(poisoned) => poisoned.into_inner().iter().map(|(k, v)| (k.clone(), v.clone())).collect(),
        }
    }

    /// Parameters whose name starts with `prefix`.
    pub fn vars_with_prefix(&self, prefix: &str) -> Vec<(String, Var)> {
        self.vars().into_iter().filter(|(k, _)| k.starts_with(prefix)).collect()
    }

    /// Number of scalars in parameters whose name starts with `prefix` (`""` for all).
    pub fn count(&self, prefix: &str) -> usize {
        self.vars_with_prefix(prefix).iter().map(|(_, v)| v.elem_count()).sum()
    }

    /// A plain (untracked) copy of every parameter, for sampling and saving.
    pub fn snapshot(&self) -> Result<HashMap<String, Tensor>> {
        self.vars().into_iter().map(|(k, v)| Ok((k, v.as_tensor().detach().copy()?))).collect()
    }

    /// Overwrites parameters from `tensors`; every parameter of the store must be present with
    /// its shape.
    pub fn load(&self, tensors: &HashMap<String, Tensor>) -> Result<()> {
        for (name, var) in self.vars() {
            let t = tensors
                .get(&name)
                .ok_or_else(|| candle_core::Error::Msg(format!("missing tensor {name}")))?;
            if t.dims() != var.dims() {
                candle_core::bail!("tensor {name}: expected shape {:?}, found {:?}", var.dims(), t.dims());
            }
            var.set(&t.to_dtype(DType::F32)?)?;
        }
        Ok(())
    }

    fn name_seed(&self, name: &str) -> u64 {
        // FNV-1a: specified, so stable across platforms and Rust versions.
        let mut h = egonav_core::hash::Fnv1a::salted(self.seed);
        h.update(name.as_bytes());
        h.finish()
    }

    fn init_tensor(&self, shape: &Shape, name: &str, init: Init) -> Result<Tensor> {
        let n = shape.elem_count();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(self.name_seed(name));
        let data: Vec<f32> = match init {
            Init::Const(c) => vec![c as f32; n],
            Init::Uniform { lo, up } => (0..n).map(|_| uniform(&mut rng, lo, up) as f32).collect(),
            Init::Randn { mean, stdev } => (0..n).map(|_| (mean + stdev * normal(&mut rng)) as f32).collect(),
            Init::Kaiming { .. } => {
                let fan_in: usize = shape.dims().iter().skip(1).product();
                let b = 1.0 / (fan_in.max(1) as f64).sqrt();
                (0..n).map(|_| uniform(&mut rng, -b, b) as f32).collect()
            }
        };
        Tensor::from_vec(data, shape.clone(), &self.device)
    }
}

impl candle_nn::var_builder::SimpleBackend for ParamStore {
    fn get(&self, s: Shape, name: &str, h: Init, dtype: DType, dev: &Device) -> Result<Tensor> {
        let mut vars =
            self.vars.lock().map_err(|_| candle_core::Error::Msg("parameter store poisoned".into()))?;
        if let Some(v) = vars.get(name) {
            if v.shape() != &s {
                candle_core::bail!("parameter {name}: shape {:?} requested, {:?} stored", s.dims(), v.dims());
            }
            return v.as_tensor().to_dtype(dtype)?.to_device(dev);
        }
        let t = self.init_tensor(&s, name, h)?;
        let var = Var::from_tensor(&t)?;
        let out = var.as_tensor().clone();
        vars.insert(name.to_string(), var);
        Ok(out)
    }

    fn get_unchecked(&self, name: &str, dtype: DType, dev: &Device) -> Result<Tensor> {
        let vars =
            self.vars.lock().map_err(|_| candle_core::Error::Msg("parameter store poisoned".into()))?;
        match vars.get(name) {
            Some(v) => v.as_tensor().to_dtype(dtype)?.to_device(dev),
            None => candle_core::bail!("parameter {name} not found"),
        }
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.vars.lock().map(|v| v.contains_key(name)).unwrap_or(false)
    }
}

/// A `VarBuilder` over plain tensors (no gradient tracking): models built from it take the fused
/// inference kernels.
pub fn frozen_var_builder(tensors: HashMap<String, Tensor>, device: &Device) -> VarBuilder<'static> {
    VarBuilder::from_tensors(tensors, DType::F32, device)
}

/// Tiny distribution helpers over a raw RNG, so sampling stays reproducible without pulling in
/// `rand_distr`.
pub(crate) mod rand_distr_free {
    use rand::Rng;

    /// Uniform in `[lo, up)`.
    pub fn uniform<R: Rng + ?Sized>(rng: &mut R, lo: f64, up: f64) -> f64 {
        lo + (up - lo) * rng.random::<f64>()
    }

    /// Standard normal (Box–Muller).
    pub fn normal<R: Rng + ?Sized>(rng: &mut R) -> f64 {
        let u1 = rng.random::<f64>().max(1e-300);
        let u2 = rng.random::<f64>();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// Standard-normal tensor from a seeded stream (test inputs, toy data).
pub fn seeded_normal(shape: &[usize], seed: u64, device: &Device) -> Result<Tensor> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| normal(&mut rng) as f32).collect();
    Tensor::from_vec(v, shape, device)
}
