//! The networks of §3.B–3.D and §4.C in candle: the scalar field encoder
//! (SFE), the 3-layer CNN for raw images, ResNet-18, the decoders that
//! pre-train them on reconstruction, and the 3-layer MLP to velocity.
//!
//! Weights are drawn from a seeded generator (candle's CPU generator cannot
//! be seeded), PyTorch's default uniform(±1/√fan_in), so a seed fixes a
//! model. Every layer knows how to write itself into an ONNX graph
//! ([`crate::export::Graph`]).

use candle_core::{D, Tensor, Var};
use candle_nn::ModuleT;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::dataset::Repr;
use crate::error::{Error, Result};
use crate::export::Graph;

/// Width of one SFE embedding (per channel).
pub const SFE_WIDTH: usize = 32;
/// Hidden width of the SFE.
pub const SFE_HIDDEN: usize = 128;
/// Hidden widths of the MLP.
pub const MLP_HIDDEN: [usize; 2] = [128, 64];
/// Embedding width of the CNN.
pub const CNN_WIDTH: usize = 256;

/// Seeded parameters.
pub struct Params {
    rng: ChaCha8Rng,
    /// Every trainable variable made so far, in order.
    pub vars: Vec<Var>,
}

impl Params {
    /// A generator seeded by `seed`.
    pub fn new(seed: u64) -> Self {
        Params {
            rng: ChaCha8Rng::seed_from_u64(seed),
            vars: Vec::new(),
        }
    }

    fn uniform(&mut self, shape: &[usize], bound: f32) -> Result<Var> {
        let n: usize = shape.iter().product();
        let data: Vec<f32> = (0..n)
            .map(|_| self.rng.random_range(-bound..=bound))
            .collect();
        let var = Var::from_tensor(&Tensor::from_vec(data, shape, &candle_core::Device::Cpu)?)?;
        self.vars.push(var.clone());
        Ok(var)
    }

    fn constant(&mut self, shape: &[usize], value: f32, trainable: bool) -> Result<Var> {
        let n: usize = shape.iter().product();
        let var = Var::from_tensor(&Tensor::from_vec(
            vec![value; n],
            shape,
            &candle_core::Device::Cpu,
        )?)?;
        if trainable {
            self.vars.push(var.clone());
        }
        Ok(var)
    }

    /// A dense layer `input → output`.
    pub fn dense(&mut self, input: usize, output: usize) -> Result<Dense> {
        let bound = 1.0 / (input as f32).sqrt();
        Ok(Dense {
            w: self.uniform(&[output, input], bound)?,
            b: self.uniform(&[output], bound)?,
        })
    }

    fn conv(
        &mut self,
        cin: usize,
        cout: usize,
        k: usize,
        stride: usize,
        bias: bool,
    ) -> Result<Conv> {
        let bound = 1.0 / ((cin * k * k) as f32).sqrt();
        Ok(Conv {
            w: self.uniform(&[cout, cin, k, k], bound)?,
            b: if bias {
                Some(self.uniform(&[cout], bound)?)
            } else {
                None
            },
            stride,
            pad: k / 2,
        })
    }

    fn bn(&mut self, c: usize) -> Result<Bn> {
        let gamma = self.constant(&[c], 1.0, true)?;
        let beta = self.constant(&[c], 0.0, true)?;
        let mean = self.constant(&[c], 0.0, false)?;
        let var = self.constant(&[c], 1.0, false)?;
        let inner = candle_nn::BatchNorm::new(
            c,
            mean.as_tensor().clone(),
            var.as_tensor().clone(),
            gamma.as_tensor().clone(),
            beta.as_tensor().clone(),
            BN_EPS,
        )?;
        Ok(Bn { inner, gamma, beta })
    }
}

const BN_EPS: f64 = 1e-5;

/// `y = x Wᵀ + b`.
pub struct Dense {
    /// `[output, input]`.
    pub w: Var,
    /// `[output]`.
    pub b: Var,
}

impl Dense {
    /// `[N, input] → [N, output]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        Ok(x.matmul(&self.w.t()?)?.broadcast_add(&self.b)?)
    }

    fn export(&self, g: &mut Graph, x: &str) -> Result<String> {
        g.gemm(x, &self.w, &self.b)
    }
}

/// A 2-D convolution, "same" padding for odd kernels.
pub struct Conv {
    w: Var,
    b: Option<Var>,
    stride: usize,
    pad: usize,
}

impl Conv {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let k = self.w.dim(2)?;
        let (h, w) = (x.dim(2)?, x.dim(3)?);
        let uneven = |n: usize| (n + 2 * self.pad - k) % self.stride != 0;
        let y = if self.stride > 1 && (uneven(h) || uneven(w)) {
            // candle's convolution gradient loses the last row or column
            // when the stride does not divide the padded extent (it has no
            // output padding); the same values come from a stride-1
            // convolution sampled every `stride` pixels.
            let full = x.conv2d(&self.w, self.pad, 1, 1, 1)?;
            let pick = |n: usize| -> Result<Tensor> {
                let idx: Vec<u32> = (0..n).step_by(self.stride).map(|i| i as u32).collect();
                Ok(Tensor::from_vec(idx.clone(), idx.len(), x.device())?)
            };
            full.index_select(&pick(full.dim(2)?)?, 2)?
                .index_select(&pick(full.dim(3)?)?, 3)?
        } else {
            x.conv2d(&self.w, self.pad, self.stride, 1, 1)?
        };
        Ok(match &self.b {
            Some(b) => y.broadcast_add(&b.reshape((1, (), 1, 1))?)?,
            None => y,
        })
    }

    fn export(&self, g: &mut Graph, x: &str, bn: Option<&Bn>) -> Result<String> {
        let w = self.w.as_tensor().clone();
        let cout = w.dim(0)?;
        let b = match &self.b {
            Some(b) => b.as_tensor().clone(),
            None => Tensor::zeros(cout, candle_core::DType::F32, w.device())?,
        };
        // Batch norm in inference form folds into the convolution.
        let (w, b) = match bn {
            Some(bn) => bn.fold(&w, &b)?,
            None => (w, b),
        };
        g.conv(x, &w, &b, self.stride, self.pad)
    }
}

/// Batch normalisation (running statistics at inference).
pub struct Bn {
    inner: candle_nn::BatchNorm,
    gamma: Var,
    beta: Var,
}

impl Bn {
    fn forward(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        Ok(self.inner.forward_t(x, train)?)
    }

    /// The convolution `(w, b)` followed by this normalisation, as one.
    fn fold(&self, w: &Tensor, b: &Tensor) -> Result<(Tensor, Tensor)> {
        let scale = self
            .gamma
            .as_tensor()
            .div(&(self.inner.running_var() + BN_EPS)?.sqrt()?)?;
        let w = w.broadcast_mul(&scale.reshape(((), 1, 1, 1))?)?;
        let b = ((b - self.inner.running_mean())? * &scale)?.add(self.beta.as_tensor())?;
        Ok((w, b))
    }
}

/// The scalar field encoder: one fully connected network shared by every
/// channel, `cells → 128 → 32`, the channels' embeddings concatenated.
pub struct Sfe {
    l1: Dense,
    l2: Dense,
    cells: usize,
}

impl Sfe {
    fn new(p: &mut Params, cells: usize) -> Result<Self> {
        Ok(Sfe {
            l1: p.dense(cells, SFE_HIDDEN)?,
            l2: p.dense(SFE_HIDDEN, SFE_WIDTH)?,
            cells,
        })
    }

    /// One embedding per channel: `[M, cells] → [M, 32]`.
    pub fn encode_channels(&self, x: &Tensor) -> Result<Tensor> {
        self.l2.forward(&self.l1.forward(x)?.relu()?)
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (n, c) = (x.dim(0)?, x.dim(1)?);
        let z = self.encode_channels(&x.reshape((n * c, self.cells))?)?;
        Ok(z.reshape((n, c * SFE_WIDTH))?)
    }

    fn export(&self, g: &mut Graph, x: &str, channels: usize) -> Result<String> {
        let flat = g.reshape(x, &[-1, self.cells as i64])?;
        let h = self.l1.export(g, &flat)?;
        let h = g.relu(&h);
        let z = self.l2.export(g, &h)?;
        g.reshape(&z, &[-1, (channels * SFE_WIDTH) as i64])
    }
}

/// The 3-layer CNN for raw images: 5×5/2 → 16, 3×3/2 → 32, 3×3/2 → 32,
/// flattened to a dense 256.
pub struct Cnn {
    convs: [Conv; 3],
    fc: Dense,
}

impl Cnn {
    fn new(p: &mut Params, [c, h, w]: [usize; 3]) -> Result<Self> {
        let convs = [
            p.conv(c, 16, 5, 2, true)?,
            p.conv(16, 32, 3, 2, true)?,
            p.conv(32, 32, 3, 2, true)?,
        ];
        let out = |n: usize| n.div_ceil(2).div_ceil(2).div_ceil(2);
        let fc = p.dense(32 * out(h) * out(w), CNN_WIDTH)?;
        Ok(Cnn { convs, fc })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut y = x.clone();
        for c in &self.convs {
            y = c.forward(&y)?.relu()?;
        }
        Ok(self.fc.forward(&y.flatten_from(1)?)?.relu()?)
    }

    fn export(&self, g: &mut Graph, x: &str) -> Result<String> {
        let mut y = x.to_string();
        for c in &self.convs {
            let z = c.export(g, &y, None)?;
            y = g.relu(&z);
        }
        let flat = g.flatten(&y);
        let z = self.fc.export(g, &flat)?;
        Ok(g.relu(&z))
    }
}

/// A ResNet basic block: two 3×3 convolutions with batch norm, and a 1×1
/// projection on the shortcut when the shape changes.
struct Block {
    c1: Conv,
    b1: Bn,
    c2: Conv,
    b2: Bn,
    down: Option<(Conv, Bn)>,
}

impl Block {
    fn new(p: &mut Params, cin: usize, cout: usize, stride: usize) -> Result<Self> {
        Ok(Block {
            c1: p.conv(cin, cout, 3, stride, false)?,
            b1: p.bn(cout)?,
            c2: p.conv(cout, cout, 3, 1, false)?,
            b2: p.bn(cout)?,
            down: if stride != 1 || cin != cout {
                Some((p.conv(cin, cout, 1, stride, false)?, p.bn(cout)?))
            } else {
                None
            },
        })
    }

    fn forward(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let y = self.b1.forward(&self.c1.forward(x)?, train)?.relu()?;
        let y = self.b2.forward(&self.c2.forward(&y)?, train)?;
        let short = match &self.down {
            Some((c, b)) => b.forward(&c.forward(x)?, train)?,
            None => x.clone(),
        };
        Ok((y + short)?.relu()?)
    }

    fn export(&self, g: &mut Graph, x: &str) -> Result<String> {
        let y = self.c1.export(g, x, Some(&self.b1))?;
        let y = g.relu(&y);
        let y = self.c2.export(g, &y, Some(&self.b2))?;
        let short = match &self.down {
            Some((c, b)) => c.export(g, x, Some(b))?,
            None => x.to_string(),
        };
        let sum = g.node("Add", &[&y, &short], vec![]);
        Ok(g.relu(&sum))
    }
}

/// ResNet-18 (He et al. 2015) on a `C`-channel input: 7×7/2 stem, 3×3/2 max
/// pool, four stages of two basic blocks (64, 128, 256, 512), global
/// average pool to 512.
pub struct ResNet18 {
    stem: Conv,
    stem_bn: Bn,
    blocks: Vec<Block>,
}

/// Embedding width of ResNet-18.
pub const RESNET_WIDTH: usize = 512;

impl ResNet18 {
    fn new(p: &mut Params, channels: usize) -> Result<Self> {
        let stem = p.conv(channels, 64, 7, 2, false)?;
        let stem_bn = p.bn(64)?;
        let mut blocks = Vec::new();
        let mut cin = 64;
        for (k, cout) in [64, 128, 256, 512].into_iter().enumerate() {
            blocks.push(Block::new(p, cin, cout, if k == 0 { 1 } else { 2 })?);
            blocks.push(Block::new(p, cout, cout, 1)?);
            cin = cout;
        }
        Ok(ResNet18 {
            stem,
            stem_bn,
            blocks,
        })
    }

    fn forward(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let y = self
            .stem_bn
            .forward(&self.stem.forward(x)?, train)?
            .relu()?;
        let mut y = max_pool_3x3_s2(&y)?;
        for b in &self.blocks {
            y = b.forward(&y, train)?;
        }
        Ok(y.mean((2, 3))?)
    }

    fn export(&self, g: &mut Graph, x: &str) -> Result<String> {
        let y = self.stem.export(g, x, Some(&self.stem_bn))?;
        let y = g.relu(&y);
        let mut y = g.max_pool(&y, 3, 2, 1);
        for b in &self.blocks {
            y = b.export(g, &y)?;
        }
        let pooled = g.node("GlobalAveragePool", &[&y], vec![]);
        Ok(g.flatten(&pooled))
    }
}

/// Max pooling, 3×3 window, stride 2, padding 1, as ONNX's `MaxPool`
/// computes it. candle's own pooling has no gradient for overlapping
/// windows, so this is the maximum of nine shifted views, sampled every
/// second pixel. Zero padding equals −∞ padding here: it follows a ReLU.
fn max_pool_3x3_s2(x: &Tensor) -> Result<Tensor> {
    let p = x.pad_with_zeros(2, 1, 1)?.pad_with_zeros(3, 1, 1)?;
    let (h, w) = (p.dim(2)? - 2, p.dim(3)? - 2);
    let mut m: Option<Tensor> = None;
    for dy in 0..3 {
        for dx in 0..3 {
            let v = p.narrow(2, dy, h)?.narrow(3, dx, w)?;
            m = Some(match m {
                Some(m) => m.maximum(&v)?,
                None => v,
            });
        }
    }
    let m = m.ok_or_else(|| Error::invalid("max pool", "empty window"))?;
    let pick = |n: usize| -> Result<Tensor> {
        let idx: Vec<u32> = (0..n).step_by(2).map(|i| i as u32).collect();
        Ok(Tensor::from_vec(idx.clone(), idx.len(), x.device())?)
    };
    Ok(m.index_select(&pick(h)?, 2)?.index_select(&pick(w)?, 3)?)
}

/// Which encoder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EncoderKind {
    /// Scalar field encoder (SF, HHD).
    Sfe,
    /// 3-layer CNN (TAC).
    Cnn,
    /// ResNet-18 (any).
    Resnet,
}

/// An encoder.
pub enum Encoder {
    /// SFE over the channels.
    Sfe(Sfe),
    /// CNN.
    Cnn(Cnn),
    /// ResNet-18.
    ResNet(Box<ResNet18>),
}

impl Encoder {
    /// A new encoder of `kind` for inputs of `shape`.
    pub fn new(p: &mut Params, kind: EncoderKind, shape: [usize; 3]) -> Result<Self> {
        Ok(match kind {
            EncoderKind::Sfe => Encoder::Sfe(Sfe::new(p, shape[1] * shape[2])?),
            EncoderKind::Cnn => Encoder::Cnn(Cnn::new(p, shape)?),
            EncoderKind::Resnet => Encoder::ResNet(Box::new(ResNet18::new(p, shape[0])?)),
        })
    }

    /// Embedding width for `channels` input channels.
    pub fn width(&self, channels: usize) -> usize {
        match self {
            Encoder::Sfe(_) => channels * SFE_WIDTH,
            Encoder::Cnn(_) => CNN_WIDTH,
            Encoder::ResNet(_) => RESNET_WIDTH,
        }
    }

    /// `[N, C, H, W] → [N, width]`.
    pub fn forward(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        match self {
            Encoder::Sfe(e) => e.forward(x),
            Encoder::Cnn(e) => e.forward(x),
            Encoder::ResNet(e) => e.forward(x, train),
        }
    }

    fn export(&self, g: &mut Graph, x: &str, channels: usize) -> Result<String> {
        match self {
            Encoder::Sfe(e) => e.export(g, x, channels),
            Encoder::Cnn(e) => e.export(g, x),
            Encoder::ResNet(e) => e.export(g, x),
        }
    }
}

/// What reconstructs an encoder's input in pre-training: for the SFE the
/// mirror network per channel (`32 → 128 → cells`), for the others a dense
/// layer from the embedding to the whole input.
pub enum Decoder {
    /// Per channel.
    Sfe(Dense, Dense),
    /// Whole input.
    Dense(Dense),
}

impl Decoder {
    /// A decoder for `encoder` on inputs of `shape`.
    pub fn new(p: &mut Params, encoder: &Encoder, shape: [usize; 3]) -> Result<Self> {
        let cells = shape[1] * shape[2];
        Ok(match encoder {
            Encoder::Sfe(_) => {
                Decoder::Sfe(p.dense(SFE_WIDTH, SFE_HIDDEN)?, p.dense(SFE_HIDDEN, cells)?)
            }
            _ => Decoder::Dense(p.dense(encoder.width(shape[0]), shape.iter().product())?),
        })
    }

    /// Reconstruction loss (mean squared error) of `x` through `encoder`.
    pub fn loss(&self, encoder: &Encoder, x: &Tensor, train: bool) -> Result<Tensor> {
        let recon = match (self, encoder) {
            (Decoder::Sfe(d1, d2), Encoder::Sfe(e)) => {
                let flat = x.reshape((x.dim(0)? * x.dim(1)?, e.cells))?;
                let z = e.encode_channels(&flat)?;
                let r = d2.forward(&d1.forward(&z)?.relu()?)?;
                return Ok(candle_nn::loss::mse(&r, &flat)?);
            }
            (Decoder::Dense(d), e) => d.forward(&e.forward(x, train)?)?,
            _ => return Err(Error::invalid("decoder", "does not match its encoder")),
        };
        Ok(candle_nn::loss::mse(&recon, &x.flatten_from(1)?)?)
    }
}

/// The 3-layer MLP from the embedding to (normalised) velocity.
pub struct Mlp {
    layers: [Dense; 3],
}

impl Mlp {
    /// `input → 128 → 64 → 3`.
    pub fn new(p: &mut Params, input: usize) -> Result<Self> {
        Ok(Mlp {
            layers: [
                p.dense(input, MLP_HIDDEN[0])?,
                p.dense(MLP_HIDDEN[0], MLP_HIDDEN[1])?,
                p.dense(MLP_HIDDEN[1], 3)?,
            ],
        })
    }

    /// `[N, input] → [N, 3]`.
    pub fn forward(&self, z: &Tensor) -> Result<Tensor> {
        let h = self.layers[0].forward(z)?.relu()?;
        let h = self.layers[1].forward(&h)?.relu()?;
        self.layers[2].forward(&h)
    }

    fn export(&self, g: &mut Graph, z: &str) -> Result<String> {
        let h = self.layers[0].export(g, z)?;
        let h = g.relu(&h);
        let h = self.layers[1].export(g, &h)?;
        let h = g.relu(&h);
        self.layers[2].export(g, &h)
    }
}

/// Input and output scaling, written into the graph: the input is divided
/// by a per-channel scale, the output multiplied by a per-axis one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalisation {
    /// Per input channel: the field's RMS over the training samples.
    pub input_scale: Vec<f32>,
    /// Per velocity axis: the label's RMS over the training samples, m/s.
    pub output_scale: [f32; 3],
}

/// A whole policy: normalisation, encoder (or none, for the linear map),
/// and head.
pub struct PolicyNet {
    /// Representation it reads.
    pub repr: Repr,
    /// `[C, H, W]`.
    pub shape: [usize; 3],
    /// Scaling.
    pub norm: Normalisation,
    /// The encoder; `None` for the linear baseline (a dense map from the
    /// flattened field).
    pub encoder: Option<Encoder>,
    /// The MLP, or the linear map.
    pub head: Head,
}

/// What maps the embedding to velocity.
pub enum Head {
    /// The 3-layer MLP.
    Mlp(Mlp),
    /// One dense layer (the linear baseline).
    Linear(Dense),
}

impl PolicyNet {
    /// Normalised input `[N, C, H, W]` → normalised velocity `[N, 3]`.
    pub fn forward(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let z = match &self.encoder {
            Some(e) => e.forward(x, train)?,
            None => x.flatten_from(1)?,
        };
        match &self.head {
            Head::Mlp(m) => m.forward(&z),
            Head::Linear(d) => d.forward(&z),
        }
    }

    /// The bias of the layer that outputs velocity.
    fn output_bias(&self) -> &Var {
        match &self.head {
            Head::Mlp(m) => &m.layers[2].b,
            Head::Linear(d) => &d.b,
        }
    }

    /// Makes the velocity at a zero field exactly zero by subtracting the
    /// net's answer to it from the output bias, and returns what was
    /// removed, m/s. A zero field is what the sensors show at tare, with
    /// nobody pushing: the robot must stay put. (A net trained only on
    /// moving samples answers it with whatever its extrapolation gives.)
    pub fn remove_rest_bias(&self) -> Result<[f32; 3]> {
        let [c, h, w] = self.shape;
        let zero = Tensor::zeros(
            (1, c, h, w),
            candle_core::DType::F32,
            &candle_core::Device::Cpu,
        )?;
        let at_rest = self.forward(&zero, false)?.detach().reshape(3)?;
        let b = self.output_bias();
        b.set(&b.as_tensor().sub(&at_rest)?.detach())?;
        let v = at_rest.to_vec1::<f32>()?;
        Ok(std::array::from_fn(|k| v[k] * self.norm.output_scale[k]))
    }

    /// Raw input → velocity, m/s: what the exported graph computes.
    pub fn predict(&self, x: &Tensor) -> Result<Tensor> {
        let c = self.shape[0];
        let inv: Vec<f32> = self.norm.input_scale.iter().map(|s| 1.0 / s).collect();
        let inv = Tensor::from_vec(inv, (1, c, 1, 1), x.device())?;
        let out = Tensor::from_slice(&self.norm.output_scale, (1, 3), x.device())?;
        let v = self.forward(&x.broadcast_mul(&inv)?, false)?;
        Ok(v.broadcast_mul(&out)?)
    }

    /// Writes the graph: scale the input, encode, map, scale the output.
    pub fn export(&self, g: &mut Graph) -> Result<String> {
        let c = self.shape[0];
        let inv: Vec<f32> = self.norm.input_scale.iter().map(|s| 1.0 / s).collect();
        let inv = g.constant(&[1, c as i64, 1, 1], &inv);
        let x = g.input().to_string();
        let scaled = g.node("Mul", &[&x, &inv], vec![]);
        let z = match &self.encoder {
            Some(e) => e.export(g, &scaled, c)?,
            None => g.flatten(&scaled),
        };
        let v = match &self.head {
            Head::Mlp(m) => m.export(g, &z)?,
            Head::Linear(d) => d.export(g, &z)?,
        };
        let out = g.constant(&[1, 3], &self.norm.output_scale);
        Ok(g.node("Mul", &[&v, &out], vec![]))
    }
}

/// Mean squared error between `[N, 3]` predictions and labels.
pub fn l2_loss(pred: &Tensor, target: &Tensor) -> Result<Tensor> {
    Ok(pred.sub(target)?.sqr()?.sum(D::Minus1)?.mean_all()?)
}
