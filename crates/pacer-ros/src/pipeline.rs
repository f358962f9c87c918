//! [`Pipeline`]: what the node does with each message, without DDS: a BEV frame becomes a
//! costmap grid under the context in force; a context message replaces the context only if it
//! is valid (else the old one stays, and the reason is returned); a mask message replaces the
//! mask. The context is encoded once per change (the fast path's cached context).

use std::path::PathBuf;
use std::time::Instant;

use pacer_core::{InputLimits, PreferenceContext};
use pacer_model::fast::{EncodedContext, FastGenerator};
use pacer_model::CostmapModel;

use crate::convert::{bev_of, mask_of, occupancy_grid, GridGeometry};
use crate::msg::{Image, OccupancyGrid};

/// The model, the context in force and the grid geometry.
pub struct Pipeline {
    model: FastGenerator,
    context: EncodedContext,
    pairs: usize,
    mask: Option<(u32, u32, Vec<bool>)>,
    geometry: GridGeometry,
    limits: InputLimits,
    context_dir: PathBuf,
}

/// One processed frame.
#[derive(Debug)]
pub struct Processed {
    /// The grid to publish.
    pub grid: OccupancyGrid,
    /// The costmap it was made of (BEV layout), for the fused map.
    pub costmap: pacer_core::Costmap,
    /// Wall time of conversion + inference + grid, ms.
    pub ms: f64,
    /// Whether the BEV was resized to the network's size.
    pub resized: bool,
}

impl Pipeline {
    /// A pipeline of `model` with `context` in force; patch paths of contexts that arrive as
    /// text are relative to `context_dir`.
    pub fn new(
        model: FastGenerator,
        context: &PreferenceContext,
        geometry: GridGeometry,
        limits: InputLimits,
        context_dir: PathBuf,
    ) -> Result<Self, String> {
        let encoded = encode(&model, context)?;
        Ok(Pipeline {
            model,
            context: encoded,
            pairs: context.len(),
            mask: None,
            geometry,
            limits,
            context_dir,
        })
    }

    /// Pairs of the context in force.
    pub fn pairs(&self) -> usize {
        self.pairs
    }

    /// Replaces the context with the YAML `text` (paths relative to the context folder); on
    /// any problem the old context stays and the reason comes back.
    pub fn set_context_yaml(&mut self, text: &str) -> Result<usize, String> {
        let ctx = PreferenceContext::from_yaml_text(
            text,
            &self.context_dir,
            std::path::Path::new("<context message>"),
            &self.limits,
        )
        .map_err(|e| e.to_string())?;
        self.context = encode(&self.model, &ctx)?;
        self.pairs = ctx.len();
        Ok(self.pairs)
    }

    /// Replaces the mask (mono8, non-zero = valid) used for the BEVs of its size.
    pub fn set_mask(&mut self, msg: &Image) -> Result<(), String> {
        let m = mask_of(msg, &self.limits)?;
        if let Some(p) = pacer_model::fit::mask_problem(&m) {
            return Err(p);
        }
        self.mask = Some((msg.width, msg.height, m));
        Ok(())
    }

    /// The costmap grid of one BEV frame, stamped with the frame's stamp.
    pub fn process(&self, msg: &Image) -> Result<Processed, String> {
        let t = Instant::now();
        let bev = bev_of(msg, &self.limits)?;
        let (w, h) = bev.dimensions();
        let resized = pacer_model::fit::size_rule(w, h)?;
        let valid = match &self.mask {
            Some((mw, mh, m)) if (*mw, *mh) == (w, h) => m.clone(),
            _ => vec![true; (w * h) as usize],
        };
        let fitted = pacer_model::fit_bev(bev, valid).map_err(|e| e.to_string())?;
        let map = self
            .model
            .costmap(&fitted.image, &fitted.valid, &self.context)
            .and_then(|m| fitted.restore(m))
            .map_err(|e| format!("inference failed: {e}"))?;
        let grid = occupancy_grid(&map, msg.header.stamp, &self.geometry);
        Ok(Processed {
            grid,
            costmap: map,
            ms: t.elapsed().as_secs_f64() * 1e3,
            resized,
        })
    }
}

fn encode(model: &FastGenerator, ctx: &PreferenceContext) -> Result<EncodedContext, String> {
    model
        .check_context(ctx)
        .map_err(|e| format!("the context does not fit the model: {e}"))?;
    model
        .encode_context(ctx)
        .map_err(|e| format!("cannot encode the context: {e}"))
}
