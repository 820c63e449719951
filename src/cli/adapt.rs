//! `clothsort adapt`: a trained model adapted to the sensor it will meet, from unlabeled
//! depth maps of that sensor (see `alignment` and docs/robustness.md).

use super::check_masks;
use super::learn::ModelFramesArgs;
use crate::camera::CameraTally;
use crate::dataset::FrameRecord;
use crate::error::{Error, Result};
use crate::features::features_of_files;
use crate::features::Backend;
use crate::model::Model;
use crate::progress::progress_bar;
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct AdaptArgs {
    /// The trained model.
    #[arg(long)]
    pub model: PathBuf,
    /// The adapted model to write (may be --model itself).
    #[arg(long)]
    pub out: PathBuf,
    // Unlabeled frames from the sensor the model will meet: at least 2, better 50 or more, of
    // garments like those it will sort (their categories are not asked for).
    #[command(flatten)]
    pub frames: ModelFramesArgs,
}

pub fn adapt_command(c: &AdaptArgs) -> Result<()> {
    let a = &c.frames;
    check_masks(&a.mask, &a.depth)?;
    if a.depth.len() < 2 {
        return Err(Error::parameter(format!(
            "adapt needs at least 2 depth maps to measure a sensor, given {}",
            a.depth.len()
        )));
    }
    let lens = a.lens.lens()?;
    let mut model = Model::load(&c.model)?;
    let params = model.frame_params()?.with_lens(lens);
    let read = a.frame.read.read_options();
    let backend = Backend::open(a.frame.backend)?;
    let bar = progress_bar(a.depth.len(), "frames", true);
    let mut cameras = CameraTally::default();
    let mut frames = Vec::with_capacity(a.depth.len());
    for (i, depth) in a.depth.iter().enumerate() {
        let mask = a.mask.get(i).map(PathBuf::as_path);
        let f = features_of_files(&backend, depth, mask, &read, &params, false)?;
        cameras.add(&f.camera, f.width, f.height);
        frames.push(FrameRecord::from_features(&f, "", ""));
        bar.inc(1);
    }
    bar.finish_and_clear();
    cameras.print_note();
    model.adapt_to(&frames)?;
    model.save(&c.out)?;
    eprintln!(
        "clothsort adapt: {} on {} unlabeled frames of the new sensor: {}",
        c.model.display(),
        frames.len(),
        c.out.display()
    );
    Ok(())
}
