//! Fusion of feature blocks into one vector, always in the authors' order: BSP (the LLC code),
//! LBP, SI, TSD (L-S-T-B = 256 + 232 + 9 + 100 = 597 dimensions by default), then the FINDDD
//! baseline's bag of features when asked for.

use crate::alignment::{ColumnMoments, MomentAlignment};
use crate::classifier::Samples;
use crate::dataset::FrameRecord;
use crate::encoding::{
    bof_encode, fit_codebook, llc_encode, sample_descriptors, BofNorm, CheckedLlcParams, Codebook,
    KMeansParams, LlcParams, PAPER_SAMPLE_SIZE,
};
use crate::error::{Error, Result};
use crate::scaler::MinMaxScaler;
use kernels_ref::bsp::CONTROLS as BSP_DIMS;
use kernels_ref::finddd::FINDDD_DIMS;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// One feature block.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Block {
    /// Weighted-LLC code of the BSP descriptors.
    Bsp,
    Lbp,
    Si,
    Tsd,
    /// Hard-assignment bag of features of the FINDDD descriptors (the baseline).
    Finddd,
}

impl Block {
    pub fn letter(self) -> char {
        match self {
            Block::Bsp => 'B',
            Block::Lbp => 'L',
            Block::Si => 'S',
            Block::Tsd => 'T',
            Block::Finddd => 'F',
        }
    }
}

/// The local descriptors a codebook block encodes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Descriptor {
    Bsp,
    Finddd,
}

impl Descriptor {
    /// Values per descriptor.
    pub fn dims(self) -> usize {
        match self {
            Descriptor::Bsp => BSP_DIMS,
            Descriptor::Finddd => FINDDD_DIMS,
        }
    }

    /// A frame's descriptors of this kind, row-major.
    pub fn of(self, f: &FrameRecord) -> &[f32] {
        match self {
            Descriptor::Bsp => &f.bsp,
            Descriptor::Finddd => &f.finddd,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Descriptor::Bsp => "BSP",
            Descriptor::Finddd => "FINDDD",
        }
    }
}

/// The encoded local blocks of one frame, those its block set needs.
#[derive(Clone, Copy, Debug, Default)]
pub struct LocalCodes<'a> {
    /// The BSP code (LLC or BoF).
    pub bsp: Option<&'a [f32]>,
    /// The FINDDD bag of features.
    pub finddd: Option<&'a [f32]>,
}

/// A non-empty set of blocks, kept in fusion order.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct BlockSet(Vec<Block>);

impl BlockSet {
    pub fn all() -> BlockSet {
        BlockSet(vec![Block::Bsp, Block::Lbp, Block::Si, Block::Tsd])
    }

    pub fn blocks(&self) -> &[Block] {
        &self.0
    }

    pub fn contains(&self, b: Block) -> bool {
        self.0.contains(&b)
    }

    /// The paper's name: the global blocks first, e.g. `L-S-T-B`.
    pub fn name(&self) -> String {
        let order = [Block::Lbp, Block::Si, Block::Tsd, Block::Bsp, Block::Finddd];
        let letters: Vec<String> =
            order.iter().filter(|b| self.contains(**b)).map(|b| b.letter().to_string()).collect();
        letters.join("-")
    }
}

impl std::str::FromStr for BlockSet {
    type Err = String;
    /// Letters B, L, S, T, F separated by commas or dashes, in any order: `B,L,S,T`, `L-S-T`.
    fn from_str(s: &str) -> std::result::Result<BlockSet, String> {
        let mut blocks = Vec::new();
        for part in s.split([',', '-']).map(str::trim).filter(|p| !p.is_empty()) {
            let b = match part.to_ascii_uppercase().as_str() {
                "B" | "BSP" => Block::Bsp,
                "L" | "LBP" => Block::Lbp,
                "S" | "SI" => Block::Si,
                "T" | "TSD" => Block::Tsd,
                "F" | "FINDDD" => Block::Finddd,
                _ => return Err(format!("unknown block `{part}` (expected B, L, S, T or F)")),
            };
            if blocks.contains(&b) {
                return Err(format!("block `{part}` given twice"));
            }
            blocks.push(b);
        }
        if blocks.is_empty() {
            return Err("no block given (expected e.g. B,L,S,T)".into());
        }
        blocks.sort();
        Ok(BlockSet(blocks))
    }
}

/// The fused vector of one frame, its local blocks taken from `codes`.
///
/// ```
/// use clothsort::fusion::{fuse, BlockSet, LocalCodes};
/// use clothsort::dataset::FrameRecord;
/// let f = FrameRecord {
///     item: "a".into(), category: "towel".into(), sensor: "stereo".into(),
///     si: vec![0.5; 9], lbp: vec![0.1; 174], tsd: vec![0.0; 100], bsp: vec![], finddd: vec![],
///     pixel_mm: 2.0,
/// };
/// let v = fuse(&"S,L".parse::<BlockSet>().unwrap(), &f, &LocalCodes::default());
/// assert_eq!(v.len(), 174 + 9);
/// assert_eq!((v[0], v[174]), (0.1f32 as f64, 0.5));
/// ```
pub fn fuse(set: &BlockSet, f: &FrameRecord, codes: &LocalCodes) -> Vec<f64> {
    let mut v = Vec::new();
    for b in set.blocks() {
        let part: &[f32] = match b {
            Block::Bsp => codes.bsp.expect("a BSP block needs the frame's BSP code"),
            Block::Lbp => &f.lbp,
            Block::Si => &f.si,
            Block::Tsd => &f.tsd,
            Block::Finddd => codes.finddd.expect("a FINDDD block needs the frame's FINDDD code"),
        };
        v.extend(part.iter().map(|&x| f64::from(x)));
    }
    v
}

/// The `(block letter, columns)` of each block of `set` in a fused vector, in fusion order.
pub fn block_layout(set: &BlockSet, f: &FrameRecord, codes: &LocalCodes) -> Vec<(String, usize)> {
    set.blocks()
        .iter()
        .map(|&b| {
            let len = match b {
                Block::Bsp => codes.bsp.map_or(0, <[f32]>::len),
                Block::Lbp => f.lbp.len(),
                Block::Si => f.si.len(),
                Block::Tsd => f.tsd.len(),
                Block::Finddd => codes.finddd.map_or(0, <[f32]>::len),
            };
            (b.letter().to_string(), len)
        })
        .collect()
}

/// How a frame's BSP descriptors become its BSP block.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
)]
pub enum BspEncoding {
    /// Weighted LLC, sum-pooled, L2 (the paper).
    #[default]
    Llc,
    /// Hard-assignment bag of features, L1: the baseline LLC is compared with.
    Bof,
}

/// How the BSP block is learned: codebook size, how many descriptors train it, the encoding.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CodebookSettings {
    pub atoms: usize,
    /// Descriptors sampled to learn the BSP codebook.
    pub sample: usize,
    pub llc: LlcParams,
    pub encoding: BspEncoding,
    /// Atoms of the FINDDD codebook (its block is always a hard-assignment BoF).
    #[serde(default = "default_finddd_atoms")]
    pub finddd_atoms: usize,
    /// Descriptors sampled to learn the FINDDD codebook.
    #[serde(default = "default_finddd_sample")]
    pub finddd_sample: usize,
}

/// The paper's FINDDD codebook size (V-A: 512; the authors' code uses 256).
pub const FINDDD_ATOMS: usize = 512;

/// Descriptors sampled to learn a FINDDD codebook. The paper samples 1e5 for FINDDD and BSP
/// alike; FINDDD's 208-d k-means at K = 512 on 1e5 descriptors takes minutes per codebook on
/// two cores (its distances are 8 times BSP's), and the experiments learn one per split, so
/// the default is 2e4 (the authors' code samples about 5e4). Pass the paper's value to
/// reproduce it exactly.
pub const FINDDD_SAMPLE: usize = 20_000;

fn default_finddd_atoms() -> usize {
    FINDDD_ATOMS
}

fn default_finddd_sample() -> usize {
    FINDDD_SAMPLE
}

impl Default for CodebookSettings {
    /// The paper: K = 256 atoms from 1e5 sampled descriptors, LLC k = 5, beta = 1e-4; 512
    /// atoms for FINDDD, from [`FINDDD_SAMPLE`] descriptors.
    fn default() -> Self {
        CodebookSettings {
            atoms: 256,
            sample: PAPER_SAMPLE_SIZE,
            llc: LlcParams::new(),
            encoding: BspEncoding::Llc,
            finddd_atoms: FINDDD_ATOMS,
            finddd_sample: FINDDD_SAMPLE,
        }
    }
}

/// A codebook of `atoms` atoms learned by k-means on a seeded sample of at most `sample` of
/// the `frames`' descriptors of kind `d`.
pub fn fit_descriptor_codebook(
    frames: &[&FrameRecord],
    d: Descriptor,
    atoms: usize,
    sample: usize,
    seed: u64,
) -> Result<Codebook> {
    let all: Vec<&[f32]> = frames.iter().map(|f| d.of(f)).collect();
    let drawn = sample_descriptors(&all, d.dims(), sample, seed)?;
    let available = drawn.len() / d.dims();
    if available < atoms {
        return Err(Error::input(format!(
            "the training frames have {available} {} descriptors, fewer than the {atoms} \
             codebook atoms",
            d.name()
        )));
    }
    let params = KMeansParams::new(atoms).seed(seed).check()?;
    fit_codebook(&params, &drawn, d.dims())
}

/// One frame's code of its `d` descriptors: weighted LLC (sum-pooled, L2) or a BoF (L1).
pub fn local_code(
    codebook: &Codebook,
    d: Descriptor,
    encoding: BspEncoding,
    llc: &CheckedLlcParams,
    f: &FrameRecord,
) -> Result<Vec<f32>> {
    match encoding {
        BspEncoding::Llc => llc_encode(llc, codebook, d.of(f)),
        BspEncoding::Bof => bof_encode(codebook, d.of(f), BofNorm::L1),
    }
}

/// Everything learned from training frames that turns a frame into a classifier input: the
/// codebook (when BSP is used) and the min-max scaler, fitted on training data only.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FeatureEncoder {
    pub blocks: BlockSet,
    /// The BSP codebook.
    pub codebook: Option<Codebook>,
    /// The FINDDD codebook (models from before FINDDD have none).
    #[serde(default)]
    pub finddd_codebook: Option<Codebook>,
    pub llc: LlcParams,
    pub encoding: BspEncoding,
    pub scaler: MinMaxScaler,
    /// Multipliers of the scaled blocks chosen by `--tune` (absent: every block weight 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub block_weights: Option<crate::tune::BlockWeights>,
    /// The training frames' raw column moments, what [`Self::adapt_to`] aligns onto (absent
    /// in models from before 2026-12-22, which cannot be adapted).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source_moments: Option<ColumnMoments>,
    /// Sensor adaptation ([`crate::alignment`]), applied to every frame's raw fused vector
    /// before the scaler (absent: frames are taken as they come).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adaptation: Option<MomentAlignment>,
}

impl FeatureEncoder {
    /// Learns the codebook from (a seeded sample of) the training frames' descriptors and the
    /// scaler from their fused vectors; returns the encoder and the scaled training rows.
    pub fn fit(
        frames: &[&FrameRecord],
        blocks: &BlockSet,
        settings: &CodebookSettings,
        seed: u64,
    ) -> Result<(FeatureEncoder, Samples)> {
        let (encoder, scaled, _) = FeatureEncoder::fit_with_raw(frames, blocks, settings, seed)?;
        Ok((encoder, scaled))
    }

    /// [`Self::fit`], also returning the fused rows before scaling.
    pub fn fit_with_raw(
        frames: &[&FrameRecord],
        blocks: &BlockSet,
        settings: &CodebookSettings,
        seed: u64,
    ) -> Result<(FeatureEncoder, Samples, Samples)> {
        let llc = settings.llc.clone().check()?;
        let learn = |block: Block, d: Descriptor, atoms: usize, sample: usize| {
            let wanted = blocks.contains(block);
            wanted.then(|| fit_descriptor_codebook(frames, d, atoms, sample, seed)).transpose()
        };
        let codebook = learn(Block::Bsp, Descriptor::Bsp, settings.atoms, settings.sample)?;
        let finddd_codebook = learn(
            Block::Finddd,
            Descriptor::Finddd,
            settings.finddd_atoms,
            settings.finddd_sample,
        )?;
        let local = LocalCodebooks {
            bsp: codebook.as_ref().map(|cb| (cb, settings.encoding)),
            finddd: finddd_codebook.as_ref(),
        };
        let raw = local.fused(blocks, frames, &llc)?;
        let scaler = MinMaxScaler::fit(&raw)?;
        let scaled = scaler.transform(&raw)?;
        let encoder = FeatureEncoder {
            blocks: blocks.clone(),
            codebook,
            finddd_codebook,
            llc: settings.llc.clone(),
            encoding: settings.encoding,
            scaler,
            block_weights: None,
            source_moments: (raw.rows() >= 2).then(|| ColumnMoments::fit(&raw)).transpose()?,
            adaptation: None,
        };
        Ok((encoder, scaled, raw))
    }

    /// The scaled classifier input of `frame` whose BSP code (when the blocks have one) was
    /// encoded elsewhere (the GPU engine's LLC or BoF); a FINDDD block is encoded here.
    pub fn encode_with_code(
        &self,
        frame: &FrameRecord,
        bsp_code: Option<&[f32]>,
    ) -> Result<Samples> {
        let llc = self.llc.clone().check()?;
        let finddd = self.local().finddd_code(frame, &llc)?;
        let codes = LocalCodes { bsp: bsp_code, finddd: finddd.as_deref() };
        let mut row = fuse(&self.blocks, frame, &codes);
        if let Some(a) = &self.adaptation {
            a.align_row(&mut row);
        }
        Ok(self.weighted(self.scaler.transform(&Samples::from_rows(&[row]))?))
    }

    /// The scaled classifier inputs of `frames` (adapted first, when the encoder is).
    pub fn encode(&self, frames: &[&FrameRecord]) -> Result<Samples> {
        let mut raw = self.raw(frames)?;
        if let Some(a) = &self.adaptation {
            raw = a.align(&raw)?;
        }
        Ok(self.weighted(self.scaler.transform(&raw)?))
    }

    /// The fused vectors of `frames` before adaptation and scaling.
    pub fn raw(&self, frames: &[&FrameRecord]) -> Result<Samples> {
        let llc = self.llc.clone().check()?;
        self.local().fused(&self.blocks, frames, &llc)
    }

    /// Adapts the encoder to the sensor of `frames` (unlabeled: only their features are
    /// read): from now on every frame's raw vector is moment-matched from these frames'
    /// moments onto the training frames'. Replaces any earlier adaptation. Errors
    /// ([`Error::Input`]) for an encoder without training moments or fewer than 2 frames.
    pub fn adapt_to(&mut self, frames: &[&FrameRecord]) -> Result<()> {
        let source = self.source_moments.clone().ok_or_else(|| {
            Error::input(
                "this model holds no training feature moments (trained before 2026-12-22): \
                 retrain it to adapt it to a sensor",
            )
        })?;
        let target = ColumnMoments::fit(&self.raw(frames)?)?;
        self.adaptation = Some(MomentAlignment::new(source, target)?);
        Ok(())
    }

    /// The `(block letter, columns)` of the fused vector (`f` gives the global blocks'
    /// lengths, the codebooks the local ones').
    pub fn layout(&self, f: &FrameRecord) -> Vec<(String, usize)> {
        let (b, fd) = (self.codebook.as_ref(), self.finddd_codebook.as_ref());
        let bsp = vec![0f32; b.map_or(0, Codebook::k)];
        let finddd = vec![0f32; fd.map_or(0, Codebook::k)];
        let codes = LocalCodes { bsp: b.map(|_| &bsp[..]), finddd: fd.map(|_| &finddd[..]) };
        block_layout(&self.blocks, f, &codes)
    }

    /// Scaled rows `x` multiplied by the block weights, when there are any.
    pub fn weighted(&self, x: Samples) -> Samples {
        match &self.block_weights {
            Some(w) => w.apply(&x),
            None => x,
        }
    }

    fn local(&self) -> LocalCodebooks<'_> {
        LocalCodebooks {
            bsp: self.codebook.as_ref().map(|cb| (cb, self.encoding)),
            finddd: self.finddd_codebook.as_ref(),
        }
    }
}

/// The codebooks of a block set's local blocks.
struct LocalCodebooks<'a> {
    bsp: Option<(&'a Codebook, BspEncoding)>,
    finddd: Option<&'a Codebook>,
}

impl LocalCodebooks<'_> {
    fn finddd_code(&self, f: &FrameRecord, llc: &CheckedLlcParams) -> Result<Option<Vec<f32>>> {
        let code = |cb| local_code(cb, Descriptor::Finddd, BspEncoding::Bof, llc, f);
        self.finddd.map(code).transpose()
    }

    /// Fused, unscaled vectors of `frames`, in parallel.
    fn fused(
        &self,
        blocks: &BlockSet,
        frames: &[&FrameRecord],
        llc: &CheckedLlcParams,
    ) -> Result<Samples> {
        let rows: Vec<Vec<f64>> = frames
            .par_iter()
            .map(|f| {
                let bsp = self.bsp.map(|(cb, e)| local_code(cb, Descriptor::Bsp, e, llc, f));
                let bsp = bsp.transpose()?;
                let finddd = self.finddd_code(f, llc)?;
                let codes = LocalCodes { bsp: bsp.as_deref(), finddd: finddd.as_deref() };
                Ok(fuse(blocks, f, &codes))
            })
            .collect::<Result<_>>()?;
        Ok(Samples::from_rows(&rows))
    }
}
