// Pose transform p_out = R p + t (paper eq. 3), fixed::transform bit for bit: R in 2^-23
// (s25), t in 1/16 mm (s32), points in mm (s32). Four register stages, one carry chain each:
//   X1 nine products | X2 R0 p0 + R1 p1, R2 p2 + t 2^19 | X3 sum | X4 rounded to mm
// en stalls every stage. The pose is static during a frame and registered here.
`default_nettype none
module pose_transform #(
  parameter integer TW = 33
) (
  input  wire          clk,
  input  wire          rst,
  input  wire          en,
  input  wire [9*32-1:0] pose_r,               // row-major, s25 in 32-bit words
  input  wire [3*32-1:0] pose_t,
  input  wire          in_valid,
  input  wire [31:0]   in_x_mm,
  input  wire [31:0]   in_y_mm,
  input  wire [31:0]   in_z_mm,
  input  wire [TW-1:0] in_tag,
  output reg           out_valid,
  output wire [95:0]   out_xyz_mm,              // {z, y, x}
  output reg  [TW-1:0] out_tag
);
  reg signed [24:0] r_q [0:8];
  reg signed [31:0] t_q [0:2];
  integer k;
  always @(posedge clk) begin
    for (k = 0; k < 9; k = k + 1) r_q[k] <= pose_r[k * 32 +: 25];
    for (k = 0; k < 3; k = k + 1) t_q[k] <= pose_t[k * 32 +: 32];
  end

  reg v1, v2, v3;
  reg [TW-1:0] tag1, tag2, tag3;
  reg signed [31:0] t1 [0:2];
  reg signed [56:0] p1 [0:8];
  reg signed [57:0] a2 [0:2], b2 [0:2];
  reg signed [58:0] s3 [0:2];
  reg signed [31:0] o4 [0:2];
  wire signed [31:0] pin [0:2];
  assign pin[0] = in_x_mm;
  assign pin[1] = in_y_mm;
  assign pin[2] = in_z_mm;
  assign out_xyz_mm = {o4[2], o4[1], o4[0]};

  genvar i;
  generate
    for (i = 0; i < 3; i = i + 1) begin : g_axis
      /* verilator lint_off UNUSEDSIGNAL */
      wire signed [58:0] rounded = s3[i] + 59'sd4194304;      // + 2^22, then >> 23
      wire signed [58:0] sh = rounded >>> 23;
      /* verilator lint_on UNUSEDSIGNAL */
      always @(posedge clk)
        if (en) begin
          p1[3 * i] <= r_q[3 * i] * pin[0];
          p1[3 * i + 1] <= r_q[3 * i + 1] * pin[1];
          p1[3 * i + 2] <= r_q[3 * i + 2] * pin[2];
          t1[i] <= t_q[i];
          a2[i] <= {p1[3 * i][56], p1[3 * i]} + {p1[3 * i + 1][56], p1[3 * i + 1]};
          b2[i] <= {p1[3 * i + 2][56], p1[3 * i + 2]} + {{7{t1[i][31]}}, t1[i], 19'd0};
          s3[i] <= {a2[i][57], a2[i]} + {b2[i][57], b2[i]};
          o4[i] <= sh[31:0];
        end
    end
  endgenerate
  always @(posedge clk) begin
    if (rst) {v1, v2, v3, out_valid} <= 4'd0;
    else if (en) {v1, v2, v3, out_valid} <= {in_valid, v1, v2, v3};
    if (en) {tag1, tag2, tag3, out_tag} <= {in_tag, tag1, tag2, tag3};
  end
endmodule
`default_nettype wire
