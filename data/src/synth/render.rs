//! Rendering one synthetic frame: the equirectangular projection of the backdrop and of the
//! figures, and the ground-truth boxes and visibilities that come out of the same pass.
//!
//! Columns are square in angle: column x looks at azimuth `((x + ½)/W − ½)·2π` (the centre
//! column faces forward, as in JRDB). Rows follow the camera's [`Projection`]: in an
//! equirectangular image row y looks at elevation `(H/2 − y − ½)·2π/W`; an annular lens's
//! profile bends that to `2·atan(u/2)` of the same `u`. Camera pitch and roll tilt the sphere;
//! for the small angles involved the elevation seen at azimuth λ is shifted by
//! `pitch·cos λ + roll·sin λ`.
//!
//! After drawing, the varied worlds develop the frame as a camera would: exposure and white
//! balance, vignetting and read noise (the classic world skips this, as it always did).

use std::f64::consts::TAU;

use image::RgbImage;

use super::backdrop::{Backdrop, mix};
use super::body::{Part, parts};
use super::scene::{Figure, Occluder, Pose, Scene};
use super::style::{Projection, WorldStyle};
use crate::clip::{Augmentation, Blur};
use crate::geometry::BBox;
use crate::rng::{Rng, mix64};
use crate::sequence::Annotation;

/// Image size and the angular size of a pixel.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Camera {
    pub width: u32,
    pub height: u32,
    /// Figures fade into the haze towards this distance.
    pub max_distance: f64,
    /// Elevation-to-row profile.
    pub projection: Projection,
}

impl Camera {
    fn px_per_rad(&self) -> f64 {
        f64::from(self.width) / TAU
    }

    /// Elevation (camera frame) of the centre of row `y`.
    fn row_elevation(&self, y: u32) -> f64 {
        let u = (0.5 * f64::from(self.height) - f64::from(y) - 0.5) / self.px_per_rad();
        match self.projection {
            Projection::Equirectangular => u,
            Projection::Annular => 2.0 * (0.5 * u).atan(),
        }
    }

    /// Continuous row of camera-frame elevation `elev`.
    fn row_of(&self, elev: f64) -> f64 {
        let u = match self.projection {
            Projection::Equirectangular => elev,
            Projection::Annular => 2.0 * (0.5 * elev).tan(),
        };
        0.5 * f64::from(self.height) - u * self.px_per_rad()
    }
}

/// One figure as seen in this frame.
struct View<'a> {
    figure: &'a Figure,
    /// Camera-relative azimuth in `[−π, π)`, and world azimuth.
    azimuth: f64,
    world_azimuth: f64,
    distance: f64,
    /// Walking direction's component across the line of sight (scales the visible leg swing).
    across: f64,
    phase: f64,
    half_stride: f64,
}

/// Pixel owner map and per-figure pixel counts, for occlusion.
struct Coverage {
    owner: Vec<u16>,
    painted: Vec<u32>,
}

impl Coverage {
    /// Pixel `idx` is now `owner`'s; a figure counts the pixels it paints.
    fn mark(&mut self, idx: usize, owner: Owner) {
        match owner {
            Owner::Figure(k) => {
                if usize::from(self.owner[idx]) != k + 1 {
                    self.painted[k] += 1;
                    self.owner[idx] = (k + 1) as u16;
                }
            }
            Owner::Occluder => self.owner[idx] = OCCLUDED,
        }
    }
}

/// One sequence's world, ready to render.
pub(crate) struct World<'a> {
    pub scene: &'a Scene,
    pub backdrop: &'a Backdrop,
    pub style: &'a WorldStyle,
    pub camera: Camera,
}

/// Renders frame time `t` into `image` (when given) and returns its annotations, sorted by id.
/// `frame_seed` varies the sensor noise from frame to frame.
pub(crate) fn render(
    world: &World,
    t: f64,
    frame_seed: u64,
    mut image: Option<&mut RgbImage>,
) -> Vec<Annotation> {
    let World {
        scene,
        backdrop,
        style,
        camera,
    } = *world;
    let pose = scene.ego.pose(t);
    let mut views = visible_figures(scene, pose, t);
    // The owner map holds u16 indices; keep the nearest figures should there ever be more.
    views.sort_by(|a, b| a.distance.total_cmp(&b.distance));
    views.truncate(usize::from(u16::MAX) - 1);
    // Painter's order: far to near, so nearer figures cover farther ones.
    views.reverse();
    if let Some(img) = image.as_deref_mut() {
        let noise = style.sensor.noise / 3.5;
        draw_backdrop(img, backdrop, camera, pose, (frame_seed, noise));
        if style.light.shadow > 0.0 {
            draw_shadows(img, &views, camera, pose, style.light.shadow);
        }
    }
    let pixels = camera.width as usize * camera.height as usize;
    let mut cover = Coverage {
        owner: vec![0; pixels],
        painted: vec![0; views.len()],
    };
    let mut boxes = vec![None; views.len()];
    let painted = (backdrop, camera, pose);
    for item in painting_order(&views, &scene.occluders) {
        match item {
            Paint::Figure(k) => {
                boxes[k] = draw_figure(&views[k], k, painted, &mut cover, image.as_deref_mut());
            }
            Paint::Occluder(i) => {
                let occluder = &scene.occluders[i];
                draw_occluder(occluder, painted, &mut cover, image.as_deref_mut());
            }
        }
    }
    if let Some(img) = image
        && !style.classic
    {
        develop(img, style, frame_seed);
    }
    annotations(&views, &boxes, &cover, camera)
}

fn visible_figures(scene: &Scene, pose: Pose, t: f64) -> Vec<View<'_>> {
    scene
        .figures
        .iter()
        .filter_map(|figure| {
            let [x, y] = figure.position(t)?;
            let world_azimuth = y.atan2(x);
            let azimuth = (world_azimuth - pose.yaw + TAU / 2.0).rem_euclid(TAU) - TAU / 2.0;
            let across =
                -figure.heading[0] * world_azimuth.sin() + figure.heading[1] * world_azimuth.cos();
            Some(View {
                figure,
                azimuth,
                world_azimuth,
                distance: x.hypot(y),
                across,
                phase: figure.step_phase(t),
                half_stride: figure.half_stride(t),
            })
        })
        .collect()
}

/// Draws the surroundings with per-pixel noise from `frame_seed`, scaled by `noise` (1: the
/// classic world's ±3.5).
fn draw_backdrop(
    img: &mut RgbImage,
    backdrop: &Backdrop,
    camera: Camera,
    pose: Pose,
    (frame_seed, noise_scale): (u64, f64),
) {
    let w = camera.width as usize;
    // Per column: world azimuth, its cosine and sine, the tilt offset, and the light.
    type Column = (f64, (f64, f64), f64, [f64; 3]);
    let columns: Vec<Column> = (0..camera.width)
        .map(|x| {
            let az = (f64::from(x) + 0.5) / camera.px_per_rad() - TAU / 2.0;
            let world = az + pose.yaw;
            let tilt = pose.pitch * az.cos() + pose.roll * az.sin();
            (
                world,
                (world.cos(), world.sin()),
                tilt,
                backdrop.light(world),
            )
        })
        .collect();
    for (y, row) in img.as_mut().chunks_exact_mut(3 * w).enumerate() {
        let elev = camera.row_elevation(y as u32);
        for (x, px) in row.chunks_exact_mut(3).enumerate() {
            let (world, cs, tilt, light) = columns[x];
            let c = backdrop.colour(world, cs, elev + tilt, pose.cam_height);
            let noise = ((mix64(frame_seed ^ ((y * w + x) as u64)) & 7) as f64 - 3.5) * noise_scale;
            for ch in 0..3 {
                px[ch] = (c[ch] * light[ch] + noise).clamp(0.0, 255.0) as u8;
            }
        }
    }
}

/// Something solid standing on the ground, as the renderer paints it: a figure or an
/// occluder.
struct Solid<'a> {
    azimuth: f64,
    world_azimuth: f64,
    distance: f64,
    height: f64,
    /// The runs it covers at height `z` metres.
    parts: &'a dyn Fn(f64) -> [Option<Part>; 4],
}

/// Whose pixels a solid's are in the coverage map.
#[derive(Clone, Copy)]
enum Owner {
    /// Figure `k` of the frame's views.
    Figure(usize),
    /// An occluder: its pixels belong to no figure.
    Occluder,
}

/// One thing to paint: figure `k` of the views, or occluder `i` of the scene.
#[derive(Clone, Copy)]
enum Paint {
    Figure(usize),
    Occluder(usize),
}

/// Figures (`views`, far to near) and occluders, far to near, so that nearer things cover
/// farther ones.
fn painting_order(views: &[View], occluders: &[Occluder]) -> Vec<Paint> {
    let mut order: Vec<(f64, Paint)> = views
        .iter()
        .enumerate()
        .map(|(k, v)| (v.distance, Paint::Figure(k)))
        .chain(occluders.iter().enumerate().map(|(i, o)| {
            let [x, y] = o.position;
            (x.hypot(y), Paint::Occluder(i))
        }))
        .collect();
    // Stable: figures at equal distances keep the views' order.
    order.sort_by(|a, b| b.0.total_cmp(&a.0));
    order.into_iter().map(|(_, p)| p).collect()
}

/// The coverage map's mark for occluders' pixels (figures are 1, 2, …).
const OCCLUDED: u16 = u16::MAX;

/// Paints figure `k` (when `image` is given), records its pixels in `cover`, and returns its
/// unclipped extent as `(left, right, top, bottom)` in continuous pixels, `left` unwrapped.
fn draw_figure(
    view: &View,
    k: usize,
    scene: (&Backdrop, Camera, Pose),
    cover: &mut Coverage,
    image: Option<&mut RgbImage>,
) -> Option<(f64, f64, f64, f64)> {
    let f = view.figure;
    let swing = view.half_stride * view.across * view.phase.sin();
    let solid = Solid {
        azimuth: view.azimuth,
        world_azimuth: view.world_azimuth,
        distance: view.distance,
        height: f.height,
        parts: &|z| parts(f, swing, z),
    };
    draw_solid(&solid, Owner::Figure(k), scene, cover, image)
}

/// Paints `solid` and records its pixels in `cover` as `owner`'s; returns its extent as
/// [`draw_figure`] does.
fn draw_solid(
    solid: &Solid,
    owner: Owner,
    (backdrop, camera, pose): (&Backdrop, Camera, Pose),
    cover: &mut Coverage,
    mut image: Option<&mut RgbImage>,
) -> Option<(f64, f64, f64, f64)> {
    let d = solid.distance;
    let tilt = pose.pitch * solid.azimuth.cos() + pose.roll * solid.azimuth.sin();
    let top = camera.row_of(((solid.height - pose.cam_height) / d).atan() - tilt);
    let bottom = camera.row_of((-pose.cam_height / d).atan() - tilt);
    let centre = (solid.azimuth + TAU / 2.0) * camera.px_per_rad();
    let light = backdrop.light(solid.world_azimuth + TAU / 2.0);
    let fog = ((d / camera.max_distance - 0.6) / 0.4).clamp(0.0, 1.0) * 0.45;
    let (mut left, mut right) = (f64::INFINITY, f64::NEG_INFINITY);
    let y0 = top.floor().max(0.0) as u32;
    let y1 = (bottom.ceil().max(0.0) as u32).min(camera.height);
    for y in y0..y1 {
        let z = pose.cam_height + d * (camera.row_elevation(y) + tilt).tan();
        if !(0.0..=solid.height).contains(&z) {
            continue;
        }
        for part in (solid.parts)(z).into_iter().flatten() {
            let xl = centre + (part.offset - part.half_width).atan2(d) * camera.px_per_rad();
            let xr = centre + (part.offset + part.half_width).atan2(d) * camera.px_per_rad();
            left = left.min(xl);
            right = right.max(xr);
            let (mut c0, mut c1) = ((xl - 0.5).ceil() as i64, (xr - 0.5).floor() as i64);
            if c1 < c0 {
                // Thinner than a pixel: still cover the nearest one, so thin limbs do not vanish.
                c0 = (0.5 * (xl + xr)).floor() as i64;
                c1 = c0;
            }
            for c in c0..=c1 {
                let x = c.rem_euclid(i64::from(camera.width)) as usize;
                cover.mark(y as usize * camera.width as usize + x, owner);
                if let Some(img) = image.as_deref_mut() {
                    // Cylinder shading across the part, then haze with distance.
                    let across = ((c as f64 + 0.5 - 0.5 * (xl + xr)) / (0.5 * (xr - xl)).max(0.5))
                        .clamp(-1.0, 1.0);
                    let shade = 0.72 + 0.28 * (1.0 - across * across);
                    let colour = match part.checks {
                        Some((alt, band)) => {
                            let lateral = ((c as f64 + 0.5 - centre) / camera.px_per_rad()).tan()
                                * d
                                - part.offset;
                            let odd = (lateral / 0.08).floor() as i64 % 2 != 0;
                            if odd == band { alt } else { part.colour }
                        }
                        None => part.colour,
                    };
                    let lit = [0, 1, 2].map(|i| colour[i] * light[i] * shade);
                    let rgb = mix(lit, backdrop.horizon, fog);
                    img.put_pixel(
                        x as u32,
                        y,
                        image::Rgb(rgb.map(|v| v.clamp(0.0, 255.0) as u8)),
                    );
                }
            }
        }
    }
    (left < right).then_some((left, right, top, bottom))
}

/// Paints an occluder standing at `position`, seen from a camera with heading `yaw`.
fn draw_occluder(
    occluder: &Occluder,
    scene: (&Backdrop, Camera, Pose),
    cover: &mut Coverage,
    image: Option<&mut RgbImage>,
) {
    let [x, y] = occluder.position;
    let world_azimuth = y.atan2(x);
    let yaw = scene.2.yaw;
    let solid = Solid {
        azimuth: (world_azimuth - yaw + TAU / 2.0).rem_euclid(TAU) - TAU / 2.0,
        world_azimuth,
        distance: x.hypot(y),
        height: occluder.height,
        parts: &|z| [occluder.run(z), None, None, None],
    };
    draw_solid(&solid, Owner::Occluder, scene, cover, image);
}

/// Darkens the ground under each figure's feet: an ellipse as wide as the shoulders' reach.
fn draw_shadows(img: &mut RgbImage, views: &[View], camera: Camera, pose: Pose, strength: f64) {
    let w = i64::from(camera.width);
    for view in views {
        let d = view.distance;
        let tilt = pose.pitch * view.azimuth.cos() + pose.roll * view.azimuth.sin();
        let foot = camera.row_of((-pose.cam_height / d).atan() - tilt);
        let centre = (view.azimuth + TAU / 2.0) * camera.px_per_rad();
        let half_w = (2.2 * view.figure.shoulder / d) * camera.px_per_rad();
        // The ground is seen at a slant: the ellipse is flatter the farther it lies.
        let half_h = (half_w * pose.cam_height / d).max(0.75);
        let rows = (foot - half_h).floor().max(0.0) as u32..(foot + half_h).ceil().max(0.0) as u32;
        for y in rows.filter(|&y| y < camera.height) {
            let dy = (f64::from(y) + 0.5 - foot) / half_h;
            for c in (centre - half_w).floor() as i64..=(centre + half_w).ceil() as i64 {
                let dx = (c as f64 + 0.5 - centre) / half_w;
                let r2 = dx * dx + dy * dy;
                if r2 < 1.0 {
                    let px = img.get_pixel_mut(c.rem_euclid(w) as u32, y);
                    let k = 1.0 - strength * (1.0 - r2);
                    px.0 = px.0.map(|v| (f64::from(v) * k) as u8);
                }
            }
        }
    }
}

/// The camera's development of a varied world's frame: defocus and motion blur, exposure and
/// white balance, darkening towards the top and bottom rows, and Gaussian read noise drawn
/// from `frame_seed`.
fn develop(img: &mut RgbImage, style: &WorldStyle, frame_seed: u64) {
    blur(img, style.sensor.blur, style.sensor.motion_blur);
    let (gain, sensor) = (style.light.gain, style.sensor);
    let h = f64::from(img.height().max(1));
    let mut rng = Rng::new(frame_seed ^ 0x5EED);
    let width = img.width() as usize * 3;
    for (y, row) in img.as_mut().chunks_exact_mut(width).enumerate() {
        let v = (y as f64 + 0.5) / h * 2.0 - 1.0;
        let fall = 1.0 - sensor.vignetting * v * v;
        for px in row.chunks_exact_mut(3) {
            for (ch, value) in px.iter_mut().enumerate() {
                let noise = if sensor.read_noise > 0.0 {
                    rng.normal(0.0, sensor.read_noise)
                } else {
                    0.0
                };
                *value = (f64::from(*value) * gain[ch] * fall + noise).clamp(0.0, 255.0) as u8;
            }
        }
    }
}

/// Blurs `img` by the clip pipeline's own passes, across the 360° seam.
fn blur(img: &mut RgbImage, sigma: f32, motion: f32) {
    let lens = Augmentation {
        blur_sigma: sigma,
        motion_blur: motion,
        ..Augmentation::IDENTITY
    };
    let (w, h) = (img.width() as usize, img.height() as usize);
    let passes = Blur::new(&lens, (h, w), w as f64);
    if !passes.is_active() {
        return;
    }
    let mut pixels: Vec<[f32; 3]> = img.pixels().map(|p| p.0.map(f32::from)).collect();
    passes.apply(&mut pixels, w);
    for (px, v) in img.pixels_mut().zip(pixels) {
        px.0 = v.map(|c| c.round().clamp(0.0, 255.0) as u8);
    }
}

/// Boxes (left edge wrapped into `[0, W)`, clipped vertically) and visible fractions.
fn annotations(
    views: &[View],
    boxes: &[Option<(f64, f64, f64, f64)>],
    cover: &Coverage,
    camera: Camera,
) -> Vec<Annotation> {
    let mut owned = vec![0u32; views.len()];
    for &o in &cover.owner {
        if o > 0 && o != OCCLUDED {
            owned[usize::from(o) - 1] += 1;
        }
    }
    let (w, h) = (f64::from(camera.width), f64::from(camera.height));
    let mut out: Vec<Annotation> = views
        .iter()
        .zip(boxes)
        .enumerate()
        .filter_map(|(k, (view, extent))| {
            let (left, right, top, bottom) = (*extent)?;
            let (top, bottom) = (top.max(0.0), bottom.min(h));
            if cover.painted[k] == 0 || bottom <= top {
                return None;
            }
            let bbox = BBox::new(left, top, right - left, bottom - top).wrapped(w);
            let visibility = owned[k] as f32 / cover.painted[k] as f32;
            Some(Annotation {
                id: view.figure.id,
                bbox,
                visibility,
            })
        })
        .collect();
    out.sort_by_key(|a| a.id);
    out
}
