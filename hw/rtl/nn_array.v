// The paper's i x k NN array (§II-C, Fig. 3/4) with its controller: query stream in (valid/
// ready) through a FIFO, the start look-up (each base's first stored point at or after the
// query's storage position, read from memory as the query leaves the FIFO), dispatch to the
// lowest-index idle row, results out through a FIFO (lowest-index finished row first). The NNT
// and look-ahead control and the base polling live in nn_row. Memory (the paper's DDR) is not
// part of the design: the test bench models it behaviourally and answers in the same cycle.
// Cycle for cycle the same as cpp/lidarnn/hw/array_model.cpp.
`default_nettype none
module nn_array #(
  parameter integer ROWS = 20,        // i: query entries
  parameter integer LANES = 10,       // k: data entries per row
  parameter integer BASES = 5,
  parameter integer AB = 16,          // points per base, positions, query ids < 2^AB
  parameter integer QFIFO_DEPTH = 8,
  parameter integer RFIFO_DEPTH = 8,
  parameter integer BW = BASES <= 1 ? 1 : $clog2(BASES)   // base index bits (derived)
) (
  input  wire                          clk,
  input  wire                          rst,
  // configuration (static during a frame)
  input  wire                          cfg_nnt_en,
  input  wire [35:0]                   cfg_nnt_mm2,
  input  wire [AB-1:0]                 cfg_lookahead,
  input  wire [AB-1:0]                 cfg_max_n,
  input  wire [BASES*AB-1:0]           cfg_n,          // stored points per base (0: absent)
  // query stream {pos, qid, z, y, x}
  input  wire                          q_valid,
  output wire                          q_ready,
  input  wire [2*AB+95:0]              q_data,
  // start look-up: position out, first_at of every base back in the same cycle
  output wire [AB-1:0]                 st_pos,
  input  wire [BASES*AB-1:0]           st_data,
  // base memory, one read port per lane
  output wire [ROWS*LANES*AB-1:0]      mem_addr,
  input  wire [ROWS*LANES*(AB+96)-1:0] mem_data,
  // result stream {computations, sq_dist_mm2, base, cell, qid}
  output wire                          r_valid,
  input  wire                          r_ready,
  output wire [(AB+3)+(36+BW+AB)+AB-1:0] r_data
);
  localparam integer R = LANES / BASES;
  localparam integer KW = 36 + BW + AB;
  localparam integer QW = 2 * AB + 96;
  localparam integer RSW = (AB + 3) + KW + AB;

  generate
    if (ROWS < 1 || ROWS > 64) begin : bad_rows
      nn_param_check_failed_rows_must_be_1_to_64 u_fail ();
    end
    if (BASES < 1 || BASES > 8) begin : bad_bases
      nn_param_check_failed_bases_must_be_1_to_8 u_fail ();
    end
    if (BW != (BASES <= 1 ? 1 : $clog2(BASES))) begin : bad_bw
      nn_param_check_failed_bw_is_derived_do_not_set_it u_fail ();
    end
    if (AB < 4 || AB > 16) begin : bad_ab
      nn_param_check_failed_addr_bits_must_be_4_to_16 u_fail ();
    end
  endgenerate

  // ---- configuration registers derived once from the static inputs ----
  reg cfg_en_q;
  reg [35:0] cfg_nnt_q;
  reg [AB:0] cfg_lp1_q;
  reg [AB-1:0] cfg_max_q;
  reg [LANES*AB-1:0] cfg_nmr_q;
  reg [LANES*(AB+2)-1:0] cfg_negn_r_q;
  reg [BASES*(AB+2)-1:0] cfg_negn_R_q;
  always @(posedge clk) begin
    cfg_en_q <= cfg_nnt_en;
    cfg_nnt_q <= cfg_nnt_mm2;
    cfg_lp1_q <= {1'b0, cfg_lookahead} + 1'b1;
    cfg_max_q <= cfg_max_n;
  end
  genvar gl;
  generate
    for (gl = 0; gl < LANES; gl = gl + 1) begin : g_cfg_lane
      localparam integer LRI = gl % R;
      localparam [AB+1:0] LR = LRI[AB+1:0];
      wire [AB+1:0] n = {2'b00, cfg_n[(gl / R) * AB +: AB]};
      wire [AB-1:0] nmr = n[AB-1:0] - LR[AB-1:0];
      always @(posedge clk) begin
        cfg_nmr_q[gl * AB +: AB] <= n > LR ? nmr : {AB{1'b0}};
        cfg_negn_r_q[gl * (AB + 2) +: AB + 2] <= LR - n;
      end
    end
    for (gl = 0; gl < BASES; gl = gl + 1) begin : g_cfg_base
      localparam integer RI = R;
      localparam [AB+1:0] RR = RI[AB+1:0];
      always @(posedge clk)
        cfg_negn_R_q[gl * (AB + 2) +: AB + 2] <= RR - {2'b00, cfg_n[gl * AB +: AB]};
    end
  endgenerate

  // ---- query FIFO, start look-up, dispatch register ----
  wire qf_full, qf_empty;
  wire [QW-1:0] qf_head;
  reg d1_valid;
  reg [QW-AB-1:0] d1_q;  // {qid, z, y, x}: the position was used by the look-up
  reg [BASES*AB-1:0] d1_start;
  wire [ROWS-1:0] row_idle, row_done;
  wire any_idle = |row_idle;
  wire disp = d1_valid && any_idle;
  wire q_pop = !qf_empty && (!d1_valid || disp);
  assign q_ready = !qf_full;
  assign st_pos = qf_head[QW-1 -: AB];
  nn_fifo #(.W(QW), .DEPTH(QFIFO_DEPTH)) u_qfifo (
    .clk(clk), .rst(rst), .push(q_valid), .din(q_data), .pop(q_pop),
    .head(qf_head), .full(qf_full), .empty(qf_empty));
  always @(posedge clk) begin
    if (rst) d1_valid <= 1'b0;
    else if (q_pop) d1_valid <= 1'b1;
    else if (disp) d1_valid <= 1'b0;
    if (q_pop) begin
      d1_q <= qf_head[QW-AB-1:0];
      d1_start <= st_data;
    end
  end
  // lowest-index idle row takes the query, lowest-index finished row gives its result
  wire [ROWS-1:0] ld_1h = row_idle & (~row_idle + 1'b1);
  wire [ROWS-1:0] done_1h = row_done & (~row_done + 1'b1);
  wire rf_full, rf_empty;
  wire [ROWS-1:0] grant = rf_full ? {ROWS{1'b0}} : done_1h;

  // ---- rows ----
  wire [ROWS*RSW-1:0] row_res;
  genvar g;
  generate
    for (g = 0; g < ROWS; g = g + 1) begin : g_row
      wire [AB-1:0] res_qid;
      wire [KW-1:0] res_key;
      wire [AB+2:0] res_comps;
      nn_row #(.LANES(LANES), .BASES(BASES), .AB(AB), .BW(BW)) u_row (
        .clk(clk), .rst(rst),
        .cfg_nnt_en(cfg_en_q), .cfg_nnt_mm2(cfg_nnt_q), .cfg_lp1(cfg_lp1_q), .cfg_max_n(cfg_max_q),
        .cfg_nmr(cfg_nmr_q), .cfg_negn_r(cfg_negn_r_q), .cfg_negn_R(cfg_negn_R_q),
        .ld(disp && ld_1h[g]), .ld_qid(d1_q[QW-AB-1 -: AB]), .ld_xyz(d1_q[95:0]), .ld_start(d1_start),
        .mem_addr(mem_addr[g * LANES * AB +: LANES * AB]),
        .mem_data(mem_data[g * LANES * (AB + 96) +: LANES * (AB + 96)]),
        .idle(row_idle[g]), .done(row_done[g]), .grant(grant[g]),
        .res_qid(res_qid), .res_key(res_key), .res_comps(res_comps));
      // one-hot select: only the granted row drives its result
      assign row_res[g * RSW +: RSW] = grant[g] ? {res_comps, res_key, res_qid} : {RSW{1'b0}};
    end
  endgenerate
  reg [RSW-1:0] res_mux;
  integer ri;
  always @* begin
    res_mux = {RSW{1'b0}};
    for (ri = 0; ri < ROWS; ri = ri + 1) res_mux = res_mux | row_res[ri * RSW +: RSW];
  end

  // ---- result FIFO ----
  // push on any finished row (the FIFO ignores it while full, exactly when grant is empty), so
  // the one-hot's carry chain feeds only the row and the data mux, not the FIFO count
  nn_fifo #(.W(RSW), .DEPTH(RFIFO_DEPTH)) u_rfifo (
    .clk(clk), .rst(rst), .push(|row_done), .din(res_mux), .pop(r_ready),
    .head(r_data), .full(rf_full), .empty(rf_empty));
  assign r_valid = !rf_empty;
endmodule
`default_nettype wire
