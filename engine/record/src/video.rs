//! Video of a run: a `VideoSink` takes chase-camera frames (the CLI's camera backend pushes them) and
//! hands them to an encoder thread that writes an animated GIF, and as PNG to the recording.
use crate::recorder::ImageSink;
use crate::RecordError;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, SyncSender};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

/// What a finished video holds.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct VideoStats {
    pub path: PathBuf,
    pub frames: u64,
    /// frames the camera failed to render (the run goes on)
    pub camera_errors: u64,
    /// mean TinyRenderer time per frame, ms
    pub render_ms_mean: f64,
    pub bytes: u64,
}

struct Frame {
    t: f64,
    width: u16,
    height: u16,
    rgb: Vec<u8>,
}

/// An animated GIF written frame by frame (NeuQuant palette per frame, speed 10).
pub struct GifWriter {
    out: Option<BufWriter<File>>,
    encoder: Option<gif::Encoder<BufWriter<File>>>,
    delay_cs: u16,
    frames: u64,
}

impl GifWriter {
    /// `delay_cs`: time between frames, in hundredths of a second
    pub fn create(path: &Path, delay_cs: u16) -> Result<GifWriter, RecordError> {
        let file = File::create(path).map_err(|e| RecordError::Write {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        Ok(GifWriter {
            out: Some(BufWriter::new(file)),
            encoder: None,
            delay_cs,
            frames: 0,
        })
    }

    /// Add an RGB frame (3 bytes per pixel, row-major); every frame must have the first frame's size.
    pub fn add(&mut self, width: u16, height: u16, rgb: &[u8]) -> Result<(), String> {
        if rgb.len() != width as usize * height as usize * 3 {
            return Err(format!(
                "frame of {} bytes is not {width}x{height} RGB",
                rgb.len()
            ));
        }
        if let Some(w) = self.out.take() {
            let mut enc = gif::Encoder::new(w, width, height, &[]).map_err(|e| e.to_string())?;
            enc.set_repeat(gif::Repeat::Infinite)
                .map_err(|e| e.to_string())?;
            self.encoder = Some(enc);
        }
        let mut frame = gif::Frame::from_rgb_speed(width, height, rgb, 10);
        frame.delay = self.delay_cs;
        if let Some(enc) = self.encoder.as_mut() {
            enc.write_frame(&frame).map_err(|e| e.to_string())?;
        }
        self.frames += 1;
        Ok(())
    }

    /// Write the trailer; returns the number of frames.
    pub fn finish(self) -> Result<u64, String> {
        if let Some(enc) = self.encoder {
            let mut w = enc.into_inner().map_err(|e| e.to_string())?;
            std::io::Write::flush(&mut w).map_err(|e| e.to_string())?;
        }
        Ok(self.frames)
    }
}

/// PNG bytes of an RGB frame.
pub fn encode_png(width: u32, height: u32, rgb: &[u8]) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, width, height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().map_err(|e| e.to_string())?;
        w.write_image_data(rgb).map_err(|e| e.to_string())?;
        w.finish().map_err(|e| e.to_string())?;
    }
    Ok(out)
}

/// (width, height, RGB bytes) of a PNG (RGB or RGBA, 8 bits).
pub fn decode_png(bytes: &[u8]) -> Result<(u32, u32, Vec<u8>), String> {
    let dec = png::Decoder::new(bytes);
    let mut reader = dec.read_info().map_err(|e| e.to_string())?;
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).map_err(|e| e.to_string())?;
    buf.truncate(info.buffer_size());
    let rgb = match (info.color_type, info.bit_depth) {
        (png::ColorType::Rgb, png::BitDepth::Eight) => buf,
        (png::ColorType::Rgba, png::BitDepth::Eight) => buf
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect(),
        other => return Err(format!("unsupported PNG layout {other:?}")),
    };
    Ok((info.width, info.height, rgb))
}

#[derive(Default)]
struct SinkState {
    tx: Option<SyncSender<Frame>>,
    handle: Option<JoinHandle<Result<u64, String>>>,
    path: PathBuf,
    camera_errors: u64,
    render_ms_sum: f64,
    renders: u64,
}

/// Where camera frames go. Create it first, hand it to the camera backend, `start` it once the output path is
/// known (before the run), `finish` it after the simulator is dropped.
#[derive(Clone, Default)]
pub struct VideoSink {
    state: Arc<Mutex<SinkState>>,
    frame_delay_cs: u16,
}

impl VideoSink {
    /// `fps`: frames per second of simulated time (the GIF plays at that rate, i.e. in sim time)
    pub fn new(fps: f64) -> Self {
        VideoSink {
            state: Arc::default(),
            frame_delay_cs: (100.0 / fps.clamp(1.0, 50.0)).round() as u16,
        }
    }

    /// Open `path` and start the encoder thread; with `images`, every frame is also recorded (PNG) on
    /// the MCAP's `/camera/chase`.
    pub fn start(&self, path: &Path, images: Option<ImageSink>) -> Result<(), RecordError> {
        let mut gif = GifWriter::create(path, self.frame_delay_cs)?;
        let (tx, rx) = mpsc::sync_channel::<Frame>(16);
        let handle = std::thread::Builder::new()
            .name("wbmpc-video".into())
            .spawn(move || -> Result<u64, String> {
                for f in rx.iter() {
                    gif.add(f.width, f.height, &f.rgb)?;
                    if let Some(sink) = &images {
                        let png = encode_png(f.width.into(), f.height.into(), &f.rgb)?;
                        sink.send(f.t, png);
                    }
                }
                gif.finish()
            })
            .map_err(|e| RecordError::Thread(e.to_string()))?;
        let mut s = self
            .state
            .lock()
            .map_err(|_| RecordError::Thread("video sink poisoned".into()))?;
        s.tx = Some(tx);
        s.handle = Some(handle);
        s.path = path.to_path_buf();
        Ok(())
    }

    /// Queue one RGB frame taken at `t` (s).
    pub fn push(&self, t: f64, width: u32, height: u32, rgb: Vec<u8>, render_ms: f64) {
        let Ok(mut s) = self.state.lock() else { return };
        s.render_ms_sum += render_ms;
        s.renders += 1;
        if let Some(tx) = &s.tx {
            // blocking: a frame costs ~46 ms to render, the encoder keeps up; never drop video frames
            let _ = tx.send(Frame {
                t,
                width: width as u16,
                height: height as u16,
                rgb,
            });
        }
    }

    /// Count a frame the camera could not take.
    pub fn camera_error(&self) {
        if let Ok(mut s) = self.state.lock() {
            s.camera_errors += 1;
        }
    }

    /// Close the GIF and wait for the encoder. Drop the simulator first (it holds frames in flight).
    pub fn finish(&self) -> Result<VideoStats, RecordError> {
        let mut s = self
            .state
            .lock()
            .map_err(|_| RecordError::Thread("video sink poisoned".into()))?;
        s.tx = None;
        let Some(handle) = s.handle.take() else {
            return Err(RecordError::Thread("video was never started".into()));
        };
        let frames = handle
            .join()
            .map_err(|_| RecordError::Thread("video encoder panicked".into()))?
            .map_err(|m| RecordError::Write {
                path: s.path.clone(),
                message: m,
            })?;
        Ok(VideoStats {
            path: s.path.clone(),
            frames,
            camera_errors: s.camera_errors,
            render_ms_mean: if s.renders > 0 {
                s.render_ms_sum / s.renders as f64
            } else {
                f64::NAN
            },
            bytes: std::fs::metadata(&s.path).map(|m| m.len()).unwrap_or(0),
        })
    }
}
