//! The simulation's cameras: MuJoCo's offscreen renderer (EGL; Mesa's software driver is
//! enough), one renderer whose camera switches between the model's `wrist` and `side`.
//!
//! Invariant: the renderer owns an OpenGL context, which is neither `Send` nor `Sync`;
//! [`SimCameras`] is built and used on the thread that steps the env.

use std::sync::Arc;

use mujoco_rs::prelude::*;
use mujoco_rs::renderer::MjRenderer;

use super::{CameraError, CameraName, Frame};

pub struct SimCameras {
    renderer: MjRenderer,
    ids: Vec<(CameraName, usize)>,
    size: u32,
}

impl SimCameras {
    /// Square `size` x `size` frames of every camera in `cameras`, for `model`.
    pub fn new(model: &MjModel, cameras: &[CameraName], size: u32) -> Result<Self, CameraError> {
        let mut ids = Vec::with_capacity(cameras.len());
        for &camera in cameras {
            let id = model
                .name_to_id(MjtObjBase::mjOBJ_CAMERA, camera.as_str())
                .ok_or(CameraError::NotInModel { camera: camera.as_str() })?;
            ids.push((camera, id));
        }
        let global = &model.vis().global;
        let limit = global.offwidth.min(global.offheight).max(0) as u32;
        if size > limit {
            return Err(CameraError::TooLarge {
                camera: cameras.first().map_or("any", |c| c.as_str()),
                size,
                limit,
            });
        }
        // What a real camera sees: no sites (the TCP marker and the like are for people).
        let options = MjvOption { sitegroup: [0; 6], ..Default::default() };
        let renderer = MjRenderer::builder()
            .width(size)
            .height(size)
            .rgb(true)
            .depth(false)
            .opts(options)
            .build(model)
            .map_err(|e| CameraError::Render(format!("{e:?}")))?;
        Ok(Self { renderer, ids, size })
    }

    /// One frame per camera, in the order given to [`SimCameras::new`], of the scene in `data`.
    pub fn capture(
        &mut self,
        data: &mut MjData<Arc<MjModel>>,
    ) -> Result<Vec<(CameraName, Frame)>, CameraError> {
        let mut frames = Vec::with_capacity(self.ids.len());
        for &(camera, id) in &self.ids {
            self.renderer.set_camera(MjvCamera::new_fixed(id));
            self.renderer.sync_data(data).map_err(|e| CameraError::Render(format!("{e:?}")))?;
            self.renderer.render().map_err(|e| CameraError::Render(format!("{e:?}")))?;
            let rgb = self
                .renderer
                .rgb_flat()
                .ok_or_else(|| CameraError::Render("no RGB buffer".into()))?
                .to_vec();
            frames.push((camera, Frame::new(self.size, self.size, rgb)?));
        }
        Ok(frames)
    }
}
