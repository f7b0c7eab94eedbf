//! Pictures: everything metarl draws, on one small paletted raster canvas, and nothing about
//! how the data in them came to be (no learners, no studies).
//!
//! - [`canvas`]: the canvas itself (rectangles, triangles, lines, a bitmap font), saved as
//!   PNG or as frames of an animated GIF;
//! - [`plot`]: line charts with spread bands, axes and legends (the studies' figures);
//! - [`qtable`]: a gridworld's Q-table as coloured triangles and greedy arrows (the gridworld
//!   lab's GIFs and the browser demo);
//! - [`render`]: frames of every environment (reach arm, MuJoCo stick bodies, gridworld,
//!   point masses, pendulum, cart-pole), for the CLI's GIFs and the Python `render()`.

pub mod canvas;
pub mod plot;
pub mod qtable;
pub mod render;
