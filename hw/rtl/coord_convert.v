// Coordinate converter (paper §II-A): raw distance + table coefficients -> x, y, z in mm,
// sensor frame, one point per cycle, fixed::convert (cpp/lidarnn/fixed/formats.hpp) bit for
// bit. The per-channel constants and the 0.01 deg sin/cos table are ROMs loaded with
// $readmemh from files the C++ model writes (hw::write_convert_tables) from the DIFOP or
// calibration file. Six register stages (the paper quotes three; ours keeps one carry chain
// per stage and the ROMs' read registers):
//   C1 channel ROM | C2 theta = az + h mod 36000, raw * CW, raw * SW | C3 trig ROM (theta, az),
//   r_xy rounded | C4 r_xy * COS/SIN, RX * COS/SIN, z + RZ | C5 sums, z rounded | C6 x, y rounded
// en stalls every stage (the whole front end moves as one pipeline).
`default_nettype none
module coord_convert #(
  parameter integer TW = 33,                  // tag bits carried with the point
  parameter CHAN_FILE = "chan.hex",           // {h - 36000 s20, h u16, SW s28, CW s28} per channel
  parameter TRIG_FILE = "trig.hex",           // {SIN s24, COS s24} per 0.01 deg, 36000 entries
  parameter OFFS_FILE = "offs.hex"            // RX, RZ (1/16 mm, s32)
) (
  input  wire          clk,
  input  wire          rst,
  input  wire          en,
  input  wire          in_valid,
  input  wire [15:0]   in_raw,
  input  wire [5:0]    in_chan,
  input  wire [15:0]   in_az_cdeg,                // 0..35999
  input  wire [TW-1:0] in_tag,
  output reg           out_valid,
  output reg  [31:0]   out_x_mm,
  output reg  [31:0]   out_y_mm,
  output reg  [31:0]   out_z_mm,
  output reg  [TW-1:0] out_tag
);
  reg [91:0] chan_rom [0:63];
  reg [47:0] trig_rom [0:35999];
  reg [31:0] offs_rom [0:1];
  initial begin
    $readmemh(CHAN_FILE, chan_rom);
    $readmemh(TRIG_FILE, trig_rom);
    $readmemh(OFFS_FILE, offs_rom);
  end
  wire signed [24:0] rx_q = offs_rom[0][24:0];
  wire signed [31:0] rz_q = offs_rom[1];

  // C1 (the sign-extension bits of the ROM word's fields are not read)
  /* verilator lint_off UNUSEDSIGNAL */
  reg v1; reg [TW-1:0] tag1; reg [15:0] raw1, az1; reg [91:0] ch1;
  /* verilator lint_on UNUSEDSIGNAL */
  // C2
  reg v2; reg [TW-1:0] tag2; reg [15:0] az2, th2; reg signed [41:0] rxy_p2, z_p2;
  // C3
  reg v3; reg [TW-1:0] tag3; reg signed [25:0] rxy3; reg signed [41:0] z3; reg [47:0] trig_th3, trig_a3;
  // C4
  reg v4; reg [TW-1:0] tag4; reg signed [49:0] pxc4, pys4; reg signed [48:0] pxo4, pyo4; reg signed [49:0] z4;
  // C5
  reg v5; reg [TW-1:0] tag5; reg signed [51:0] xs5, ys5; reg signed [31:0] z5;

  wire signed [24:0] cw = ch1[24:0], sw = ch1[52:28];
  wire [15:0] h = ch1[71:56];
  wire signed [19:0] hm = ch1[91:72];
  /* verilator lint_off UNUSEDSIGNAL */
  wire [16:0] th_a = {1'b0, az1} + {1'b0, h};
  wire signed [20:0] th_b = $signed({5'd0, az1}) + hm;          // az + h - 36000
  /* verilator lint_on UNUSEDSIGNAL */
  wire signed [16:0] raw_s = {1'b0, raw1};
  wire signed [41:0] rxy_round = rxy_p2 + 42'sd32768;          // + 2^15, then >> 16
  wire signed [23:0] cos_th = trig_th3[23:0], sin_th = trig_th3[47:24];
  wire signed [23:0] cos_a = trig_a3[23:0], sin_a = trig_a3[47:24];
  wire signed [49:0] z_round = z4 + 50'sd524288;               // + 2^19, then >> 20
  wire signed [51:0] x_round = xs5 + 52'sd33554432;            // + 2^25, then >> 26
  wire signed [51:0] y_round = 52'sd33554432 - ys5;            // y = -(sums), rounded
  /* verilator lint_off UNUSEDSIGNAL */
  wire signed [49:0] z_sh = z_round >>> 20;
  wire signed [51:0] x_sh = x_round >>> 26, y_sh = y_round >>> 26;
  wire signed [41:0] rxy_sh = rxy_round >>> 16;
  /* verilator lint_on UNUSEDSIGNAL */

  always @(posedge clk) begin
    if (rst) begin
      {v1, v2, v3, v4, v5, out_valid} <= 6'd0;
    end else if (en) begin
      v1 <= in_valid; v2 <= v1; v3 <= v2; v4 <= v3; v5 <= v4; out_valid <= v5;
    end
    if (en) begin
      // C1: channel constants
      ch1 <= chan_rom[in_chan]; raw1 <= in_raw; az1 <= in_az_cdeg; tag1 <= in_tag;
      // C2: azimuth of the laser, both wraps computed in parallel; the channel products
      th2 <= th_b[20] ? th_a[15:0] : th_b[15:0];
      az2 <= az1; tag2 <= tag1;
      rxy_p2 <= raw_s * cw;
      z_p2 <= raw_s * sw;
      // C3: trig ROM (two read ports), r_xy to 1/16 mm
      trig_th3 <= trig_rom[th2]; trig_a3 <= trig_rom[az2];
      rxy3 <= rxy_sh[25:0]; z3 <= z_p2; tag3 <= tag2;
      // C4: the four products, lens height
      pxc4 <= rxy3 * cos_th; pys4 <= rxy3 * sin_th;
      pxo4 <= rx_q * cos_a; pyo4 <= rx_q * sin_a;
      z4 <= {{8{z3[41]}}, z3} + {{2{rz_q[31]}}, rz_q, 16'd0};
      tag4 <= tag3;
      // C5: sums; z to mm
      xs5 <= {{2{pxc4[49]}}, pxc4} + {{3{pxo4[48]}}, pxo4};
      ys5 <= {{2{pys4[49]}}, pys4} + {{3{pyo4[48]}}, pyo4};
      z5 <= z_sh[31:0]; tag5 <= tag4;
      // C6: x, y to mm
      out_x_mm <= x_sh[31:0]; out_y_mm <= y_sh[31:0]; out_z_mm <= z5; out_tag <= tag5;
    end
  end
endmodule
`default_nettype wire
