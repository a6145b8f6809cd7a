function lmgist_golden(toolbox, crops_file, out_file, boundary)
% lmgist_golden(toolbox, crops_file, out_file, boundary)
%
% GIST of every crop in crops_file (one 24x24 crop a line, row by row) by LMgist.m of the
% LabelMe toolbox found at the folder toolbox, with the parameters of peac's extractor:
% imageSize 24, orientationsPerScale [8 8 8 8], numberBlocks 4, fc_prefilt 4. Writes one
% line of 512 values per crop to out_file, in LMgist's order.
%
% LMgist.m assigns param.boundaryExtension = 32 itself, whatever the caller passes. For
% any other boundary this runs a temporary copy of that same file in which that one
% assignment reads the requested value; nothing else is changed.
%
% Needs Octave's image package (padarray, imresize).

pkg load image
features = fullfile(toolbox, 'features');
addpath(fullfile(toolbox, 'imagemanipulation'));  % imresizecrop
addpath(features);
if boundary ~= 32
  text = fileread(fullfile(features, 'LMgist.m'));
  fixed = 'param.boundaryExtension = 32;';
  if numel(strfind(text, fixed)) ~= 1
    error('lmgist_golden: %s does not assign the boundary extension once as expected', fullfile(features, 'LMgist.m'));
  end
  text = strrep(text, fixed, sprintf('param.boundaryExtension = %d;', boundary));
  folder = tempname();
  mkdir(folder);
  fid = fopen(fullfile(folder, 'LMgist.m'), 'w');
  fwrite(fid, text);
  fclose(fid);
  addpath(folder);  % first on the path: shadows the original for this run
end

crops = load('-ascii', crops_file);
side = 24;
out = zeros(size(crops, 1), 512);
for k = 1:size(crops, 1)
  img = uint8(reshape(crops(k, :), side, side)');  % rows were written row by row
  param = struct();
  param.imageSize = [side side];
  param.orientationsPerScale = [8 8 8 8];
  param.numberBlocks = 4;
  param.fc_prefilt = 4;
  out(k, :) = LMgist(img, '', param);
end

fid = fopen(out_file, 'w');
for k = 1:size(out, 1)
  fprintf(fid, '%.9g ', out(k, 1:end - 1));
  fprintf(fid, '%.9g\n', out(k, end));
end
fclose(fid);
if boundary ~= 32
  rmpath(folder);
  confirm_recursive_rmdir(false, 'local');
  rmdir(folder, 's');
end
end
