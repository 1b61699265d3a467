// The whole pipeline of the paper (Fig. 2): slots of a frame in sensor order -> coordinate
// converter -> pose transform -> NN array. Slots without a return flow through the front end and
// are dropped before the array (they find nothing and cost nothing). The front end is one
// pipeline under one enable: it stalls while its last stage holds a point the array's query
// FIFO cannot take. Cycle for cycle the C++ model hw::simulate_top.
`default_nettype none
module lidarnn_top #(
  parameter integer ROWS = 20,
  parameter integer LANES = 10,
  parameter integer BASES = 5,
  parameter integer AB = 16,
  parameter integer QFIFO_DEPTH = 8,
  parameter integer RFIFO_DEPTH = 8,
  parameter CHAN_FILE = "chan.hex",
  parameter TRIG_FILE = "trig.hex",
  parameter OFFS_FILE = "offs.hex",
  parameter integer BW = BASES <= 1 ? 1 : $clog2(BASES)
) (
  input  wire                          clk,
  input  wire                          rst,
  input  wire                          cfg_nnt_en,
  input  wire [35:0]                   cfg_nnt_mm2,
  input  wire [AB-1:0]                 cfg_lookahead,
  input  wire [AB-1:0]                 cfg_max_n,
  input  wire [BASES*AB-1:0]           cfg_n,
  input  wire [9*32-1:0]               pose_r,
  input  wire [3*32-1:0]               pose_t,
  // slots {point, qid 16, pos 16, chan 8, az_cdeg 16, raw 16}
  input  wire                          in_valid,
  output wire                          in_ready,
  input  wire [72:0]                   in_data,
  output wire [AB-1:0]                 st_pos,
  input  wire [BASES*AB-1:0]           st_data,
  output wire [ROWS*LANES*AB-1:0]      mem_addr,
  input  wire [ROWS*LANES*(AB+96)-1:0] mem_data,
  output wire                          r_valid,
  input  wire                          r_ready,
  output wire [(AB+3)+(36+BW+AB)+AB-1:0] r_data
);
  localparam integer TW = 1 + 2 * AB;   // {point, qid, pos}
  wire cv_valid, xf_valid, q_ready;
  wire [31:0] cv_x, cv_y, cv_z;
  wire [TW-1:0] cv_tag, xf_tag;
  wire [95:0] xf_xyz;
  wire xf_point = xf_tag[TW-1];
  wire en = !(xf_valid && xf_point && !q_ready);
  assign in_ready = en;
  /* verilator lint_off UNUSEDSIGNAL */
  wire [72:0] in_w = in_data;            // qid/pos above AB bits and chan above 6 bits unused
  /* verilator lint_on UNUSEDSIGNAL */
  coord_convert #(.TW(TW), .CHAN_FILE(CHAN_FILE), .TRIG_FILE(TRIG_FILE), .OFFS_FILE(OFFS_FILE)) u_conv (
    .clk(clk), .rst(rst), .en(en), .in_valid(in_valid), .in_raw(in_w[15:0]), .in_chan(in_w[37:32]),
    .in_az_cdeg(in_w[31:16]), .in_tag({in_w[72], in_w[56 +: AB], in_w[40 +: AB]}),
    .out_valid(cv_valid), .out_x_mm(cv_x), .out_y_mm(cv_y), .out_z_mm(cv_z), .out_tag(cv_tag));
  pose_transform #(.TW(TW)) u_xf (
    .clk(clk), .rst(rst), .en(en), .pose_r(pose_r), .pose_t(pose_t), .in_valid(cv_valid),
    .in_x_mm(cv_x), .in_y_mm(cv_y), .in_z_mm(cv_z), .in_tag(cv_tag),
    .out_valid(xf_valid), .out_xyz_mm(xf_xyz), .out_tag(xf_tag));
  // query {pos, qid, z, y, x}
  nn_array #(.ROWS(ROWS), .LANES(LANES), .BASES(BASES), .AB(AB), .QFIFO_DEPTH(QFIFO_DEPTH),
             .RFIFO_DEPTH(RFIFO_DEPTH)) u_array (
    .clk(clk), .rst(rst), .cfg_nnt_en(cfg_nnt_en), .cfg_nnt_mm2(cfg_nnt_mm2),
    .cfg_lookahead(cfg_lookahead), .cfg_max_n(cfg_max_n), .cfg_n(cfg_n),
    .q_valid(xf_valid && xf_point), .q_ready(q_ready),
    .q_data({xf_tag[AB-1:0], xf_tag[2*AB-1:AB], xf_xyz}),
    .st_pos(st_pos), .st_data(st_data), .mem_addr(mem_addr), .mem_data(mem_data),
    .r_valid(r_valid), .r_ready(r_ready), .r_data(r_data));
endmodule
`default_nettype wire
