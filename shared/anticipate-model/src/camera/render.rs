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

/// Renders tick `tick`'s frame into `out` (`cfg.frame_bytes()` long; a
/// shorter one is filled as far as it goes): the ball at image position
/// `ball` (pos1, pos2 of x, m) with the camera at `camera` (pos1, pos2 of
/// c, m, which places the texture). Three passes over the bytes: the
/// background, the ball's box, the noise. The same arguments give the
/// same bytes, in every process.
pub fn render(cfg: &CameraConfig, ball: [f64; 2], camera: [f64; 2], tick: u64, out: &mut [u8]) {
    draw_scene(cfg, ball, camera, out);
    Noise::new(cfg.seed, tick, cfg.noise).add(out);
}

/// The sensor noise of tick `tick`'s frame drawn ahead, one draw a byte
/// (`out` is made `cfg.frame_bytes()` long; empty without noise): it
/// depends on the tick alone, so a world can draw it before it knows the
/// state the frame shows, off the control loop's path.
pub fn draw_noise(cfg: &CameraConfig, tick: u64, out: &mut Vec<i16>) {
    out.clear();
    let noise = Noise::new(cfg.seed, tick, cfg.noise);
    if noise.table.is_some() {
        out.resize(cfg.frame_bytes(), 0);
        noise.each(out.len(), |n, d| out[n] = d);
    }
}

/// `render` with the noise drawn ahead (`draw_noise` of the same tick):
/// the same bytes.
pub fn render_drawn(
    cfg: &CameraConfig,
    ball: [f64; 2],
    camera: [f64; 2],
    noise: &[i16],
    out: &mut [u8],
) {
    draw_scene(cfg, ball, camera, out);
    for (v, d) in out.iter_mut().zip(noise) {
        bump(v, *d);
    }
}

/// The frame without its noise: the background, then the ball.
fn draw_scene(cfg: &CameraConfig, ball: [f64; 2], camera: [f64; 2], out: &mut [u8]) {
    let ch = cfg.encoding.channels();
    let stride = cfg.stride();
    let texture = Texture::new(cfg, camera);
    for (j, row) in out.chunks_mut(stride).enumerate() {
        match texture.kind {
            Background::Plain => row.fill(PLAIN_GREY),
            Background::Texture => {
                // A square spans 8 columns: its grey is drawn once.
                let mut last: Option<(i64, u8)> = None;
                let c2 = texture.cell_row(j);
                for (i, px) in row.chunks_mut(ch).enumerate() {
                    let c1 = texture.cell_column(i);
                    let g = match last {
                        Some((c, g)) if c == c1 => g,
                        _ => texture.grey(c1, c2),
                    };
                    last = Some((c1, g));
                    px.fill(g);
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

/// Seeded sensor noise: for each byte of tick k's frame a draw that depends
/// on (seed, k, byte) alone, approximately Gaussian (the sum of four
/// uniform bytes of a hash, scaled to unit variance), times `std`, rounded
/// to whole grey levels and added with saturation. One 64-bit hash serves
/// two bytes.
struct Noise {
    key: u64,
    /// The rounded draw for each sum of four bytes (0 ..= 1020), on the
    /// stack (no allocation per frame); `None` without noise.
    table: Option<[i16; 1021]>,
}

impl Noise {
    fn new(seed: u64, tick: u64, std: f64) -> Self {
        // Four uniforms on 0..=255: variance 4 (256^2 - 1) / 12.
        let unit = (4.0 * (256.0f64 * 256.0 - 1.0) / 12.0).sqrt();
        let table = (std > 0.0).then(|| {
            std::array::from_fn(|sum| {
                let z = (sum as f64 - 510.0) * std / unit;
                floor(z + 0.5) as i16
            })
        });
        Self {
            key: mix(seed ^ mix(tick)),
            table,
        }
    }

    fn add(&self, out: &mut [u8]) {
        self.each(out.len(), |n, d| bump(&mut out[n], d));
    }

    /// Calls `f` with each byte's index and draw, for `len` bytes (what
    /// `add` adds).
    fn each(&self, len: usize, mut f: impl FnMut(usize, i16)) {
        let Some(table) = &self.table else {
            return;
        };
        let draw = |h: u64| {
            let sum = (h & 0xFF) + ((h >> 8) & 0xFF) + ((h >> 16) & 0xFF) + ((h >> 24) & 0xFF);
            table[sum as usize]
        };
        for n in 0..len.div_ceil(2) {
            let h = mix(self.key ^ (n as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            f(2 * n, draw(h));
            if 2 * n + 1 < len {
                f(2 * n + 1, draw(h >> 32));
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
