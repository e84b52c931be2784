//! What the camera sees at tick k: the ball, a disc of `ball_radius_m`,
//! at the image position x = v - c (eq. 18), over the background, with
//! seeded sensor noise. Written in place into a frame the caller owns
//! (the world's loaned sample), row by row, without allocating.
//!
//! Pixel (i, j) is column i from the left and row j from the top; its
//! centre lies at (i + 1/2, j + 1/2). The image centre (width/2, height/2)
//! is the camera's axis: x = 0 there, pos1 to the right, pos2 up. A pixel
//! on the ball's rim takes the share of its area the disc covers
//! (approximated by the distance of its centre to the rim), so that the
//! frame moves smoothly with a ball that moves less than a pixel.

use super::config::{Background, CameraConfig, Encoding};

/// Grey of the ball (mono8) and its red, green and blue (rgb8).
pub const BALL_GREY: u8 = 224;
/// The ball's colour in rgb8: its red is `BALL_GREY`, the channel the
/// tracker reads.
pub const BALL_RGB: [u8; 3] = [BALL_GREY, 128, 32];
/// Grey of the plain background.
pub const PLAIN_GREY: u8 = 48;
/// The texture's greys lie in `TEXTURE_GREYS.0 .. TEXTURE_GREYS.1`.
pub const TEXTURE_GREYS: (u8, u8) = (32, 96);
/// Side of a texture square, pixels (fixed to the world in metres).
pub const TEXTURE_CELL_PX: f64 = 8.0;

/// The ball's centre in pixel coordinates for an image position
/// `(pos1, pos2)` in metres.
pub fn to_pixels(cfg: &CameraConfig, pos: [f64; 2]) -> [f64; 2] {
    [
        f64::from(cfg.width) / 2.0 + pos[0] / cfg.metres_per_pixel,
        f64::from(cfg.height) / 2.0 - pos[1] / cfg.metres_per_pixel,
    ]
}

/// The image position in metres of a point in pixel coordinates.
pub fn to_metres(cfg: &CameraConfig, px: [f64; 2]) -> [f64; 2] {
    [
        (px[0] - f64::from(cfg.width) / 2.0) * cfg.metres_per_pixel,
        (f64::from(cfg.height) / 2.0 - px[1]) * cfg.metres_per_pixel,
    ]
}

/// A camera's renderer: the scenario's `[camera]` and the pool of its
/// sensor noise, drawn once (`Noise`). Cheap to clone (the pool is
/// shared).
#[derive(Debug, Clone, PartialEq)]
pub struct Renderer {
    cfg: CameraConfig,
    noise: Noise,
}

impl Renderer {
    /// The renderer of a validated `[camera]` (draws its noise's pool: 2
    /// MiB, a few ms).
    pub fn new(cfg: &CameraConfig) -> Self {
        Self {
            cfg: cfg.clone(),
            noise: Noise::new(cfg.seed, cfg.noise),
        }
    }

    /// The camera it renders.
    pub fn config(&self) -> &CameraConfig {
        &self.cfg
    }

    /// Renders tick `tick`'s frame into `out` (`cfg.frame_bytes()` long; a
    /// shorter one is filled as far as it goes): the ball at image position
    /// `ball` (pos1, pos2 of x, m) with the camera at `camera` (pos1, pos2
    /// of c, m, which places the texture). Two passes over the bytes, the
    /// background and the noise, beside the ball's box. The same arguments
    /// give the same bytes, in every process.
    pub fn render(&self, ball: [f64; 2], camera: [f64; 2], tick: u64, out: &mut [u8]) {
        draw_scene(&self.cfg, ball, camera, out);
        self.noise.add(tick, self.cfg.stride(), out);
    }
}

/// The frame without its noise: the background, then the ball.
fn draw_scene(cfg: &CameraConfig, ball: [f64; 2], camera: [f64; 2], out: &mut [u8]) {
    let stride = cfg.stride();
    let texture = Texture::new(cfg, camera);
    // The texture's square row of the row above, whose bytes a row of the
    // same squares copies.
    let mut band = None;
    for j in 0..out.len().div_ceil(stride) {
        let (above, rest) = out.split_at_mut(j * stride);
        let len = stride.min(rest.len());
        let row = &mut rest[..len];
        match texture.kind {
            Background::Plain => row.fill(PLAIN_GREY),
            Background::Texture => {
                let c2 = texture.cell_row(j);
                if band == Some(c2) {
                    row.copy_from_slice(&above[(j - 1) * stride..][..row.len()]);
                } else {
                    texture.fill_row(row, cfg.encoding.channels(), c2);
                    band = Some(c2);
                }
            }
        }
    }
    draw_ball(cfg, ball, out);
}

/// The ball over the background: each pixel of its box takes the share
/// of the disc that covers it, rounded to a grey.
fn draw_ball(cfg: &CameraConfig, ball: [f64; 2], out: &mut [u8]) {
    let (ch, stride) = (cfg.encoding.channels(), cfg.stride());
    let [bu, bv] = to_pixels(cfg, ball);
    let r = cfg.ball_radius_px();
    // Rows and columns the disc may touch.
    let span = |c: f64, n: u32| {
        let lo = (c - r - 1.0).floor().max(0.0);
        let hi = (c + r + 1.0).ceil().min(f64::from(n));
        (lo as usize, hi.max(lo) as usize)
    };
    let (i0, i1) = span(bu, cfg.width);
    let (j0, j1) = span(bv, cfg.height);
    for j in j0..j1 {
        let Some(row) = out.get_mut(j * stride..(j + 1) * stride) else {
            break;
        };
        let dy = j as f64 + 0.5 - bv;
        for i in i0..i1 {
            let dx = i as f64 + 0.5 - bu;
            let cover = (r + 0.5 - (dx * dx + dy * dy).sqrt()).clamp(0.0, 1.0);
            if cover == 0.0 {
                continue;
            }
            for (c, v) in row[i * ch..(i + 1) * ch].iter_mut().enumerate() {
                let fg = match cfg.encoding {
                    Encoding::Mono8 => BALL_GREY,
                    Encoding::Rgb8 => BALL_RGB[c],
                };
                let bg = f64::from(*v);
                // Rounded half up by the cast (`round` is a library call on
                // the baseline x86-64 target).
                *v = (bg + cover * (f64::from(fg) - bg) + 0.5) as u8;
            }
        }
    }
}

/// The background's grey at a pixel.
struct Texture {
    kind: Background,
    seed: u64,
    /// World position (m) of pixel coordinate (0, 0), and metres a pixel.
    origin: [f64; 2],
    mpp: f64,
}

impl Texture {
    fn new(cfg: &CameraConfig, camera: [f64; 2]) -> Self {
        let [o1, o2] = to_metres(cfg, [0.0, 0.0]);
        Self {
            kind: cfg.background,
            seed: cfg.seed,
            origin: [camera[0] + o1, camera[1] + o2],
            mpp: cfg.metres_per_pixel,
        }
    }

    /// Fills a row of the squares' row `c2` (`ch` bytes a pixel). A square
    /// spans 8 columns: its grey is drawn once.
    fn fill_row(&self, row: &mut [u8], ch: usize, c2: i64) {
        let mut last: Option<(i64, u8)> = None;
        for (i, px) in row.chunks_mut(ch).enumerate() {
            let c1 = self.cell_column(i);
            let g = match last {
                Some((c, g)) if c == c1 => g,
                _ => self.grey(c1, c2),
            };
            last = Some((c1, g));
            px.fill(g);
        }
    }

    /// The texture square of column i and of row j.
    fn cell_column(&self, i: usize) -> i64 {
        floor((self.origin[0] + (i as f64 + 0.5) * self.mpp) / self.cell())
    }

    fn cell_row(&self, j: usize) -> i64 {
        floor((self.origin[1] - (j as f64 + 0.5) * self.mpp) / self.cell())
    }

    fn cell(&self) -> f64 {
        TEXTURE_CELL_PX * self.mpp
    }

    /// The grey of the texture square (c1, c2).
    fn grey(&self, c1: i64, c2: i64) -> u8 {
        let h = mix(self.seed ^ mix(c1 as u64) ^ mix(c2 as u64).rotate_left(32));
        let (lo, hi) = TEXTURE_GREYS;
        lo + (h % u64::from(hi - lo)) as u8
    }
}

/// The largest integer not above `q` (`f64::floor` is a library call on the
/// baseline x86-64 target; this runs per pixel). `q` is a frame's world
/// coordinate in squares, far inside i64.
fn floor(q: f64) -> i64 {
    let t = q as i64;
    if (t as f64) > q { t - 1 } else { t }
}

/// Draws of the pool of a camera's sensor noise; a power of two above the
/// longest row (8192 rgb8 pixels, 24,576 bytes).
const NOISE_POOL: usize = 1 << 20;

/// Seeded sensor noise: a pool of `NOISE_POOL` draws, draw n depending on
/// (seed, n) alone, approximately Gaussian (the sum of four uniform bytes
/// of a hash, scaled to unit variance) times `std`, rounded to whole grey
/// levels. Row j of tick k's frame adds, byte by byte and with saturation,
/// the pool's draws from an offset that depends on (seed, k, j) alone: a
/// frame costs one pass over its bytes, not a hash for every pixel. Every
/// byte's draw has the pool's distribution; two rows of a frame take
/// overlapping windows of the pool for about one pair of rows in a
/// thousand at VGA (the noise of one then repeats, shifted, in the other).
#[derive(Debug, Clone, PartialEq)]
struct Noise {
    key: u64,
    /// Empty without noise.
    pool: std::sync::Arc<[i16]>,
}

impl Noise {
    fn new(seed: u64, std: f64) -> Self {
        // Four uniforms on 0..=255: variance 4 (256^2 - 1) / 12.
        let unit = (4.0 * (256.0f64 * 256.0 - 1.0) / 12.0).sqrt();
        let table: [i16; 1021] = std::array::from_fn(|sum| {
            let z = (sum as f64 - 510.0) * std / unit;
            floor(z + 0.5) as i16
        });
        let draw = |h: u64| {
            let sum = (h & 0xFF) + ((h >> 8) & 0xFF) + ((h >> 16) & 0xFF) + ((h >> 24) & 0xFF);
            table[sum as usize]
        };
        let key = mix(seed);
        let len = if std > 0.0 { NOISE_POOL } else { 0 };
        // One 64-bit hash serves two draws.
        let pool = (0..len)
            .map(|n| {
                let h = mix(key ^ ((n / 2) as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
                draw(if n % 2 == 0 { h } else { h >> 32 })
            })
            .collect();
        Self { key, pool }
    }

    /// Adds tick `tick`'s noise to a frame of rows `stride` bytes long.
    fn add(&self, tick: u64, stride: usize, out: &mut [u8]) {
        if self.pool.is_empty() {
            return;
        }
        let frame = mix(self.key ^ mix(tick));
        // A validated camera's rows are far shorter than the pool; a longer
        // one would take noise on its first `NOISE_POOL` bytes only.
        let span = stride.min(self.pool.len());
        let offsets = (self.pool.len() - span + 1) as u64;
        for (j, row) in out.chunks_mut(stride).enumerate() {
            let h = mix(frame ^ (j as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            let from = (h % offsets) as usize;
            for (v, d) in row.iter_mut().zip(&self.pool[from..from + span]) {
                bump(v, *d);
            }
        }
    }
}

/// Adds a draw to a byte, with saturation.
fn bump(v: &mut u8, d: i16) {
    *v = (i16::from(*v) + d).clamp(0, 255) as u8;
}

/// splitmix64's finaliser: a bijective mix of 64 bits.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}
