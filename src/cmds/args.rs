//! Camera and view options shared by the verbs, and their parsers. They fill the same
//! [`CameraSpec`] and [`ViewSpec`] as the configuration file, so one validation covers both.

use crate::config::{CameraSpec, LensField, LensKind, Mount, ProjectionKind, ViewKind, ViewSpec};
use crate::remap::{Antialias, Interp};
use clap::Args;

/// Parses `X,Y` into two numbers.
pub fn parse_pair(s: &str) -> Result<[f64; 2], String> {
    let v = parse_list(s, 2)?;
    Ok([v[0], v[1]])
}

/// Parses a comma-separated list of exactly `n` numbers.
pub fn parse_list(s: &str, n: usize) -> Result<Vec<f64>, String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != n {
        return Err(format!("expected {n} comma-separated numbers, got \"{s}\""));
    }
    parts.iter().map(|p| p.parse::<f64>().map_err(|_| format!("\"{p}\" is not a number"))).collect()
}

/// Parses a comma-separated list of exactly `N` numbers into an array.
pub fn parse_array<const N: usize>(s: &str) -> Result<[f64; N], String> {
    let v = parse_list(s, N)?;
    let mut out = [0.0; N];
    out.copy_from_slice(&v);
    Ok(out)
}

/// Parses `WxH`.
pub fn parse_size(s: &str) -> Result<[u32; 2], String> {
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(|| format!("expected WIDTHxHEIGHT, got \"{s}\""))?;
    let p = |t: &str| t.trim().parse::<u32>().map_err(|_| format!("\"{t}\" is not a whole number of pixels"));
    Ok([p(w)?, p(h)?])
}

/// Options that describe the input camera (SPEC §3).
#[derive(Debug, Clone, Default, Args)]
pub struct CameraArgs {
    /// equirect | fisheye | dual-fisheye | flat | cylindrical [default: equirect]
    #[arg(long, value_name = "KIND", value_parser = str::parse::<ProjectionKind>)]
    pub projection: Option<ProjectionKind>,
    /// equidistant | equisolid | stereographic | orthographic | kannala-brandt [default: equidistant]
    #[arg(long, value_name = "MODEL", value_parser = str::parse::<LensKind>)]
    pub lens: Option<LensKind>,
    /// Field of view in degrees (fisheye default 180, dual fisheye 190).
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    pub fov: Option<f64>,
    /// Image-circle centre in pixels [default: image centre].
    #[arg(long, value_name = "X,Y", value_parser = parse_pair, allow_negative_numbers = true)]
    pub center: Option<[f64; 2]>,
    /// Image-circle radius in pixels at θ = fov/2 [default: min(W, H)/2].
    #[arg(long, value_name = "PX", allow_negative_numbers = true)]
    pub radius: Option<f64>,
    /// Focal scale in pixels, instead of deriving it from radius and fov.
    #[arg(long, value_name = "PX", allow_negative_numbers = true)]
    pub focal: Option<f64>,
    /// Kannala–Brandt distortion coefficients.
    #[arg(long, value_name = "K1,K2,K3,K4", value_parser = parse_array::<4>, allow_negative_numbers = true)]
    pub kb: Option<[f64; 4]>,
    /// ceiling | floor | wall [default: ceiling for fisheye, wall otherwise]
    #[arg(long, value_name = "MOUNT", value_parser = str::parse::<Mount>)]
    pub mount: Option<Mount>,
    /// Extra yaw of the installation, degrees.
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    pub camera_yaw: Option<f64>,
    /// Extra pitch of the installation, degrees.
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    pub camera_pitch: Option<f64>,
    /// Extra roll of the installation, degrees.
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    pub camera_roll: Option<f64>,
}

impl CameraArgs {
    /// The options as a camera specification.
    pub fn spec(&self) -> CameraSpec {
        CameraSpec {
            projection: self.projection,
            lens: self.lens.map(LensField::Model),
            fov: self.fov,
            center: self.center,
            radius: self.radius,
            focal: self.focal,
            k: self.kb,
            mount: self.mount,
            camera_yaw: self.camera_yaw,
            camera_pitch: self.camera_pitch,
            camera_roll: self.camera_roll,
            ..CameraSpec::default()
        }
    }

    /// True when any option was given.
    pub fn any(&self) -> bool {
        self.spec() != CameraSpec::default()
    }
}

/// Options that describe the output view (SPEC §3).
#[derive(Debug, Clone, Default, Args)]
pub struct ViewArgs {
    /// flat | cylindrical | cylinder-flat | equirect | fisheye [default: flat]
    #[arg(long = "view", value_name = "KIND", value_parser = str::parse::<ViewKind>)]
    pub kind: Option<ViewKind>,
    /// Centre azimuth of the view, degrees (0 = forward, positive = right).
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    pub azimuth: Option<f64>,
    /// Centre elevation of the view, degrees (positive = up).
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    pub elevation: Option<f64>,
    /// Roll of the view, degrees.
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    pub roll: Option<f64>,
    /// Horizontal field of view, degrees (flat default 90; cylindrical and equirect 360).
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    pub hfov: Option<f64>,
    /// Output size [default: 1920x1080 for flat views].
    #[arg(long, value_name = "WxH", value_parser = parse_size)]
    pub size: Option<[u32; 2]>,
    /// nearest | bilinear | bicubic | lanczos3 [default: bicubic]
    #[arg(long, value_name = "KERNEL", value_parser = str::parse::<Interp>)]
    pub interp: Option<Interp>,
    /// auto | off: filter where the view shrinks the source [default: auto]
    #[arg(long, value_name = "MODE", value_parser = str::parse::<Antialias>)]
    pub antialias: Option<Antialias>,
    /// Colour outside the lens [default: 0,0,0].
    #[arg(long, value_name = "R,G,B", value_parser = parse_rgb)]
    pub background: Option<[u8; 3]>,
}

fn parse_rgb(s: &str) -> Result<[u8; 3], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 3 {
        return Err(format!("expected R,G,B, got \"{s}\""));
    }
    let p = |t: &str| t.parse::<u8>().map_err(|_| format!("\"{t}\" is not 0..=255"));
    Ok([p(parts[0])?, p(parts[1])?, p(parts[2])?])
}

impl ViewArgs {
    /// The options as a view specification.
    pub fn spec(&self) -> ViewSpec {
        ViewSpec {
            kind: self.kind,
            azimuth: self.azimuth,
            elevation: self.elevation,
            roll: self.roll,
            hfov: self.hfov,
            size: self.size,
            interp: self.interp,
            antialias: self.antialias,
            background: self.background,
            ..ViewSpec::default()
        }
    }

    /// True when any option was given.
    pub fn any(&self) -> bool {
        self.spec() != ViewSpec::default()
    }
}
